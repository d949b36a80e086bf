"""SimEnv for one tabletop task: success predicates, object features and scripted experts."""

from __future__ import annotations

import numpy as np

from uqvla_sim.envs.experts import (
    CLOSE,
    Expert,
    Phase,
    PushExpert,
    WaypointExpert,
    draw_grasp_plan,
    draw_place_plan,
    pick_phases,
    place_phases,
)
from uqvla_sim.envs.geometry import rot_z, wrap_to_quarter_turn, yaw_of_wxyz
from uqvla_sim.envs.robosuite_base import RobosuiteSimEnv, common_env_kwargs
from uqvla_sim.envs.tabletop.scene import (
    BIN_FLOOR,
    BIN_INNER_HALF,
    BIN_WALL_HEIGHT,
    CAN_BOTTOM,
    CAN_RADIUS,
    CUBE_HALF,
    LAYOUT_VERSION,
    PLATE_HALF_HEIGHT,
    PLATE_RADIUS,
    REGION_CENTER,
    REGION_HALF,
    TabletopScene,
    sample_layout,
)
from uqvla_sim.envs.tabletop.tasks import TabletopTask

IDENTITY_XYZW = np.array([0.0, 0.0, 0.0, 1.0])


class TabletopEnv(RobosuiteSimEnv):
    def __init__(self, task: TabletopTask, *, camera_size: int = 128, render: bool = True) -> None:
        self.tabletop = task
        super().__init__(task.spec, camera_size=camera_size, render=render)
        self.scene: TabletopScene = self.env
        self.ids = self.scene.body_ids
        self.obj_model = self.scene.scene_objects[task.obj]

    def set_task(self, task: TabletopTask) -> None:
        """Switch to another task of the same scene without rebuilding the mujoco model."""
        self.tabletop = task
        self.task = task.spec
        self.obj_model = self.scene.scene_objects[task.obj]
        self._pool = None
        self._expert = None
        self._init_state_id = -1

    # ---- construction ----
    def _make_robosuite_env(self, camera_size: int) -> TabletopScene:
        return TabletopScene(
            **common_env_kwargs(camera_size, self.render_enabled), initialization_noise=None
        )

    def model_signature(self) -> str:
        return f"{super().model_signature()};layout={LAYOUT_VERSION}"

    def _table_top_z(self) -> float:
        return self.env.table_z

    def _randomize_scene(self, rng: np.random.Generator) -> None:
        self.env.place_all(sample_layout(rng))
        # Small joint noise on the arm (robosuite's default magnitude), from the same seed.
        robot = self.env.robots[0]
        idx = robot._ref_joint_pos_indexes
        self.env.sim.data.qpos[idx] = np.array(robot.init_qpos) + rng.normal(0.0, 0.02, len(idx))

    # ---- geometry of the scene, read from the live state ----
    def pos(self, name: str) -> np.ndarray:
        return self.body_pos(self.ids[name])

    def bottom_z(self, name: str) -> float:
        """Height of an object's lowest point (objects stay upright in these tasks)."""
        z = self.pos(name)[2]
        return float(z - (CAN_BOTTOM if name == "can" else CUBE_HALF))

    def grasp_height(self, name: str) -> float:
        """Where the fingers close, measured from the object's bottom."""
        return 0.07 if name == "can" else CUBE_HALF

    def yaw(self, name: str) -> float:
        return yaw_of_wxyz(self.body_quat_wxyz(self.ids[name]))

    def finger_clearance(self, name: str, yaw: float) -> float:
        """Free space (m) around both fingertips if `name` were grasped with hand yaw `yaw`."""
        axis = np.array([-np.sin(yaw), np.cos(yaw)])  # the fingers close along this line
        centre = self.pos(name)[:2]
        tips = [centre + axis * 0.06, centre - axis * 0.06]
        worst = np.inf
        for other in self.ids:
            if other == name:
                continue
            p = self.pos(other)[:2]
            for tip in tips:
                if other == "bin":
                    local = np.abs(rot_z(self.yaw("bin"))[:2, :2].T @ (tip - p))
                    gap = np.linalg.norm(np.maximum(local - (BIN_INNER_HALF + 0.008), 0.0))
                elif other == "plate":
                    gap = np.linalg.norm(tip - p) - PLATE_RADIUS
                else:
                    gap = np.linalg.norm(tip - p) - (
                        CAN_RADIUS if other == "can" else CUBE_HALF * 1.42
                    )
                worst = min(worst, gap)
        return float(worst)

    def grasp_yaw(self, name: str) -> float:
        """Hand yaw for a top grasp: aligned with a cube face (or free for the can), choosing
        among the equivalent yaws the one whose fingertips stay clear of the other objects."""
        if name == "can":
            candidates = [0.0, np.pi / 4, -np.pi / 4, np.pi / 2]
        else:
            base = wrap_to_quarter_turn(self.yaw(name))
            candidates = [base, base + np.pi / 2 if base < 0 else base - np.pi / 2]
        key = (name, *np.round(self.pos(name)[:2] / 0.005), round(self.yaw(name) / 0.05))
        cached = self._yaw_cache.get(key)
        if cached is None:
            scores = [min(self.finger_clearance(name, y), 0.03) - 0.01 * abs(y) for y in candidates]
            cached = float(candidates[int(np.argmax(scores))])
            self._yaw_cache = {key: cached}
        return cached

    def held(self) -> bool:
        return self.grasping(self.obj_model)

    def in_bin(self, name: str) -> bool:
        local = rot_z(self.yaw("bin")).T @ (self.pos(name) - self.pos("bin"))
        margin = BIN_INNER_HALF - (0.01 if name == "can" else 0.005)
        floor_top = self.pos("bin")[2] - BIN_WALL_HEIGHT / 2 + BIN_FLOOR
        return bool(
            abs(local[0]) < margin
            and abs(local[1]) < margin
            and self.bottom_z(name) < floor_top + 0.02
        )

    def on_plate(self, name: str) -> bool:
        d = np.linalg.norm(self.pos(name)[:2] - self.pos("plate")[:2])
        top = self.pos("plate")[2] + PLATE_HALF_HEIGHT
        return bool(d < PLATE_RADIUS - 0.015 and abs(self.bottom_z(name) - top) < 0.01)

    def in_region(self, name: str) -> bool:
        d = np.abs(self.pos(name)[:2] - REGION_CENTER)
        margin = REGION_HALF - 0.01
        return bool(np.all(d < margin) and self.bottom_z(name) < self.table_z + 0.01)

    def stacked(self, top: str, bottom: str) -> bool:
        dz = self.pos(top)[2] - self.pos(bottom)[2]
        dxy = np.linalg.norm(self.pos(top)[:2] - self.pos(bottom)[:2])
        return bool(
            dxy < 0.02
            and abs(dz - 2 * CUBE_HALF) < 0.006
            and self.touching(self.scene.scene_objects[top], self.scene.scene_objects[bottom])
        )

    # ---- SimEnv ----
    def success(self) -> bool:
        t, skill = self.tabletop, self.task.skill
        if skill == "pick_lift":
            return self.bottom_z(t.obj) > self.table_z + 0.05 and self.held()
        if skill == "pick_place":
            return self.in_bin(t.obj) and not self.held()
        if skill == "place_on_plate":
            return self.on_plate(t.obj) and not self.held()
        if skill == "stack":
            return self.stacked(t.obj, str(t.target)) and not self.held()
        if skill == "push":
            return self.in_region(t.obj)
        if skill == "place_in_region":
            return self.in_region(t.obj) and not self.held()
        raise ValueError(f"skill: unknown skill {skill!r}")

    def _feature_poses(self) -> tuple[np.ndarray, np.ndarray]:
        obj = self.pose7(self.ids[self.tabletop.obj])
        target = self.tabletop.target
        if target is None:
            tgt = np.zeros(7)
        elif target == "region":
            tgt = np.concatenate([[*REGION_CENTER, self.table_z], IDENTITY_XYZW])
        else:
            tgt = self.pose7(self.ids[target])
        return obj, tgt

    def _make_expert(self, rng: np.random.Generator) -> Expert:
        t, skill, tz = self.tabletop, self.task.skill, self.table_z
        obj = t.obj
        if skill == "push":
            return PushExpert(
                lambda: self.pos(obj), lambda: REGION_CENTER, CUBE_HALF, tz, rng, goal_tol=0.012
            )
        g = self.grasp_height(obj)
        grasp = draw_grasp_plan(rng)
        self._yaw_cache: dict = {}
        if obj == "can":
            grasp.grasp_depth = float(rng.uniform(-0.01, 0.005))
        grasp_yaw = lambda: self.grasp_yaw(obj)  # noqa: E731
        phases = pick_phases(
            lambda: self.pos(obj),
            lambda: self.bottom_z(obj) + g,
            grasp_yaw,
            grasp,
            tz,
            lifted=lambda: self.bottom_z(obj) > tz + 0.03 and self.held(),
        )
        if skill == "pick_lift":
            hold = phases[-1]
            phases.append(
                Phase("hold", hold.target, CLOSE, hold.yaw, tol=1.0, min_steps=200, max_steps=200)
            )
            return WaypointExpert(phases, rng)
        place = draw_place_plan(rng)
        carry_z = tz + 0.13 + g

        def hand_over_bottom() -> float:
            # The tall can slips a little in the grip while lifted: place it by where its
            # bottom really is, so it is set down gently instead of dropped (and tipped).
            if obj == "can":
                return float(self.robot_view().eef_pos[2] - self.bottom_z(obj))
            return g

        if skill == "pick_place":
            floor_top = lambda: self.pos("bin")[2] - BIN_WALL_HEIGHT / 2 + BIN_FLOOR  # noqa: E731
            place.place_offset = rng.uniform(-0.02, 0.02, size=2)
            place.release_height = float(rng.uniform(0.01, 0.03))
            goal = lambda: self.pos("bin")  # noqa: E731
            release_z = lambda: floor_top() + hand_over_bottom()  # noqa: E731
        elif skill == "place_on_plate":
            place.place_offset = rng.uniform(-0.015, 0.015, size=2)
            goal = lambda: self.pos("plate")  # noqa: E731
            release_z = lambda: self.pos("plate")[2] + PLATE_HALF_HEIGHT + hand_over_bottom()  # noqa: E731
        elif skill == "stack":
            place.place_offset = rng.uniform(-0.003, 0.003, size=2)
            place.release_height = float(rng.uniform(0.004, 0.008))
            base = str(t.target)
            goal = lambda: self.pos(base)  # noqa: E731
            release_z = lambda: self.pos(base)[2] + CUBE_HALF + g  # noqa: E731
        elif skill == "place_in_region":
            place.place_offset = rng.uniform(-0.012, 0.012, size=2)
            goal = lambda: REGION_CENTER  # noqa: E731
            release_z = lambda: tz + hand_over_bottom()  # noqa: E731
        else:
            raise ValueError(f"skill: unknown skill {skill!r}")
        if obj == "can" and skill in ("place_on_plate", "place_in_region"):
            place.release_height = float(rng.uniform(0.002, 0.008))
        held_yaw = phases[-1].yaw
        phases += place_phases(goal, release_z, carry_z, held_yaw, place, holding=self.held)
        return WaypointExpert(phases, rng)


__all__ = ["TabletopEnv", "CAN_RADIUS"]
