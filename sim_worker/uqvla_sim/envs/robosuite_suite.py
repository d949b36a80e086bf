"""Plain robosuite 1.4 environments (Lift, Stack, PickPlaceCan) behind the SimEnv interface.

Initial states come from robosuite's own placement samplers, seeded per state index, and are
stored like every other pool; success is robosuite's `_check_success`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from uqvla_sim.env_api import TaskSpec
from uqvla_sim.envs.experts import (
    CLOSE,
    Expert,
    Phase,
    WaypointExpert,
    draw_grasp_plan,
    draw_place_plan,
    pick_phases,
    place_phases,
)
from uqvla_sim.envs.geometry import wrap_to_quarter_turn, yaw_of_wxyz
from uqvla_sim.envs.robosuite_base import RobosuiteSimEnv, common_env_kwargs

SUITE = "robosuite"
IDENTITY_XYZW = np.array([0.0, 0.0, 0.0, 1.0])


def _spec(name: str, skill: str, texts: tuple[str, ...], max_steps: int) -> TaskSpec:
    return TaskSpec(
        task_id=f"{SUITE}/{name}",
        instruction=texts[0],
        paraphrases=texts[1:],
        skill=skill,
        max_steps=max_steps,
        num_init_states=50,
        suite=SUITE,
        split="target",
    )


TASKS: dict[str, TaskSpec] = {
    "Lift": _spec(
        "Lift",
        "pick_lift",
        (
            "lift the red cube",
            "pick up the red cube",
            "raise the red block off the table",
            "grab the red cube and lift it",
            "pick the red block up",
        ),
        200,
    ),
    "Stack": _spec(
        "Stack",
        "stack",
        (
            "stack the red cube on the green cube",
            "put the red block on top of the green block",
            "place the red cube onto the green cube",
            "pick up the red cube and stack it on the green one",
            "set the red block on the green block",
        ),
        300,
    ),
    "PickPlaceCan": _spec(
        "PickPlaceCan",
        "pick_place",
        (
            "put the can in its bin",
            "move the can to the target bin",
            "pick up the can and place it in the right bin",
            "transfer the soda can into its compartment",
            "place the can into the bin on the other side",
        ),
        400,
    ),
}


class RobosuiteTaskEnv(RobosuiteSimEnv):
    def __init__(self, name: str, *, camera_size: int = 128, render: bool = True) -> None:
        self.name = name
        super().__init__(TASKS[name], camera_size=camera_size, render=render)

    def _make_robosuite_env(self, camera_size: int) -> Any:
        import robosuite

        return robosuite.make(
            self.name, **common_env_kwargs(camera_size, self.render_enabled), use_object_obs=False
        )

    def _table_top_z(self) -> float:
        if self.name == "PickPlaceCan":
            return float(self.env.bin1_pos[2])
        return float(self.env.model.mujoco_arena.table_top_abs[2])

    def _randomize_scene(self, rng: np.random.Generator) -> None:
        pass  # robosuite's sampler already placed the objects from the seeded global RNG

    def success(self) -> bool:
        return bool(self.env._check_success())

    # ---- per-env object handles ----
    def _obj(self) -> tuple[Any, int]:
        e = self.env
        if self.name == "Lift":
            return e.cube, e.cube_body_id
        if self.name == "Stack":
            return e.cubeA, e.cubeA_body_id
        can = e.objects[e.object_to_id["can"]]
        return can, e.obj_body_id[can.name]

    def _feature_poses(self) -> tuple[np.ndarray, np.ndarray]:
        _, body = self._obj()
        obj = self.pose7(body)
        if self.name == "Lift":
            return obj, np.zeros(7)
        if self.name == "Stack":
            return obj, self.pose7(self.env.cubeB_body_id)
        target = self.env.target_bin_placements[self.env.object_to_id["can"]]
        return obj, np.concatenate([target, IDENTITY_XYZW])

    def _make_expert(self, rng: np.random.Generator) -> Expert:
        model, body = self._obj()
        tz = self.table_z
        pos = lambda: self.body_pos(body)  # noqa: E731
        if self.name == "PickPlaceCan":
            half = 0.06  # can body origin above its bottom, as in robosuite's can.xml
            grasp_z = lambda: self.body_pos(body)[2] + 0.01  # noqa: E731
            grasp_yaw = lambda: 0.0  # noqa: E731
        else:
            half = float(model.size[2])
            grasp_z = lambda: self.body_pos(body)[2]  # noqa: E731
            grasp_yaw = lambda: wrap_to_quarter_turn(yaw_of_wxyz(self.body_quat_wxyz(body)))  # noqa: E731
        plan = draw_grasp_plan(rng)
        held = lambda: self.grasping(model)  # noqa: E731
        phases = pick_phases(
            pos,
            grasp_z,
            grasp_yaw,
            plan,
            tz,
            lifted=lambda: self.body_pos(body)[2] - half > tz + 0.03 and held(),
        )
        if self.name == "Lift":
            last = phases[-1]
            phases.append(
                Phase("hold", last.target, CLOSE, last.yaw, tol=1.0, min_steps=200, max_steps=200)
            )
            return WaypointExpert(phases, rng)
        place = draw_place_plan(rng)
        if self.name == "Stack":
            base = self.env.cubeB_body_id
            base_half = float(self.env.cubeB.size[2])
            place.place_offset = rng.uniform(-0.003, 0.003, size=2)
            place.release_height = float(rng.uniform(0.004, 0.008))
            goal = lambda: self.body_pos(base)  # noqa: E731
            release_z = lambda: self.body_pos(base)[2] + base_half + 2 * half - half  # noqa: E731
            carry_z = tz + 0.15
        else:
            target = self.env.target_bin_placements[self.env.object_to_id["can"]]
            place.place_offset = rng.uniform(-0.02, 0.02, size=2)
            place.release_height = float(rng.uniform(0.02, 0.04))
            goal = lambda: target  # noqa: E731
            release_z = lambda: float(target[2]) + 0.07  # noqa: E731
            carry_z = tz + 0.25
        phases += place_phases(goal, release_z, carry_z, phases[-1].yaw, place, holding=held)
        return WaypointExpert(phases, rng)


def make_robosuite_env(
    task_id: str, *, camera_size: int = 128, render: bool = True
) -> RobosuiteTaskEnv:
    name = task_id.split("/", 1)[1] if "/" in task_id else ""
    if name not in TASKS:
        raise ValueError(f"task_id: unknown robosuite task {task_id!r} (have {sorted(TASKS)})")
    return RobosuiteTaskEnv(name, camera_size=camera_size, render=render)
