"""SimEnv on top of a robosuite 1.4 single-arm Panda env with the OSC_POSE controller.

Cameras exist in the model but robosuite never renders them on its own (use_camera_obs=False);
`observe(render=True)` renders the two cameras on demand through the offscreen context, so
control steps between decisions cost physics only. An env made with ``render=False`` has no
offscreen context at all.
"""

from __future__ import annotations

import abc
import contextlib
import zlib
from collections.abc import Iterator
from typing import Any

import numpy as np

from uqvla_client.types import Observation
from uqvla_sim.env_api import ACTION_DIM, CONTROL_HZ, FEATURE_DIM, StepResult, TaskSpec
from uqvla_sim.envs.experts import Expert, RobotView
from uqvla_sim.envs.geometry import quat_xyzw_to_axis_angle
from uqvla_sim.envs.init_states import InitStatePool, load_or_generate
from uqvla_sim.envs.robosuite_stepping import step_control

ROBOSUITE_CAMERAS = {"agentview": "agentview", "wrist": "robot0_eye_in_hand"}


def controller_config() -> dict:
    from robosuite import load_controller_config

    return load_controller_config(default_controller="OSC_POSE")


def common_env_kwargs(camera_size: int, render: bool = True) -> dict[str, Any]:
    """robosuite kwargs shared by every backend built on robosuite.

    ``render`` False builds no offscreen GL context: creating one (MuJoCo's ``MjrContext``,
    which uploads the scene's meshes and textures to Mesa's software GL) was 0.92 s of a
    1.1-s tabletop build, for envs that never render (a low-dim policy's rollouts and
    demonstrations). The physics does not depend on it (tests/sim/test_sim_robosuite_stepping.py).
    """
    return dict(
        robots="Panda",
        controller_configs=controller_config(),
        has_renderer=False,
        has_offscreen_renderer=render,
        use_camera_obs=False,
        camera_names=list(ROBOSUITE_CAMERAS.values()),
        camera_heights=camera_size,
        camera_widths=camera_size,
        control_freq=CONTROL_HZ,
        horizon=100_000,
        ignore_done=True,
        hard_reset=False,
    )


@contextlib.contextmanager
def preserved_global_rng() -> Iterator[None]:
    """robosuite samples placements / joint noise from numpy's global RNG; keep callers' state."""
    state = np.random.get_state()
    try:
        yield
    finally:
        np.random.set_state(state)


def make_render_current(sim: Any) -> None:
    """Make `sim`'s own offscreen GL context current.

    robosuite's MjRenderContext neither renders nor frees in its own context: in a process
    holding several envs (the worker env cache) a render draws with whichever context was
    made current last, and closing an env frees its GL objects (same ids) in *that* context,
    corrupting another env's textures. Call this before rendering and before closing.
    """
    ctx = getattr(sim, "_render_context_offscreen", None)
    if ctx is not None:
        ctx.gl_ctx.make_current()


def render_camera(sim: Any, camera: str, width: int, height: int) -> np.ndarray:
    """One offscreen render (raw OpenGL rows, bottom-up) in `sim`'s own GL context."""
    make_render_current(sim)
    return sim.render(camera_name=camera, width=width, height=height)


def stable_seed(*parts: object) -> int:
    return zlib.crc32("/".join(str(p) for p in parts).encode())


class RobosuiteSimEnv(abc.ABC):
    """Shared reset / observe / step / render logic; subclasses define the task."""

    def __init__(self, task: TaskSpec, *, camera_size: int = 128, render: bool = True) -> None:
        if camera_size not in (64, 84, 96, 128, 224, 256):
            raise ValueError(
                f"camera_size: expected one of 64/84/96/128/224/256, got {camera_size}"
            )
        self.task = task
        self.camera_size = camera_size
        self.render_enabled = render
        with preserved_global_rng():
            # Some robosuite objects draw their size from the global RNG when built (Lift's
            # cube): seed it so the model, and so the stored states, are the same everywhere.
            np.random.seed(stable_seed(task.task_id, "model") % (2**31 - 1))
            self.env = self._make_robosuite_env(camera_size)
            self.env.reset()
        self.robot = self.env.robots[0]
        self.table_z = float(self._table_top_z())
        self._pool: InitStatePool | None = None
        self._expert: Expert | None = None
        self._expert_rng = np.random.default_rng(0)
        self._steps = 0
        self._init_state_id = -1

    # ---- subclass hooks -------------------------------------------------------------
    @abc.abstractmethod
    def _make_robosuite_env(self, camera_size: int) -> Any: ...

    @abc.abstractmethod
    def _table_top_z(self) -> float: ...

    @abc.abstractmethod
    def _randomize_scene(self, rng: np.random.Generator) -> None:
        """Place objects (and robot joint noise) for a new initial state; called after reset."""

    @abc.abstractmethod
    def success(self) -> bool: ...

    @abc.abstractmethod
    def _feature_poses(self) -> tuple[np.ndarray, np.ndarray]:
        """(object pose 7, target pose 7) as pos + quat xyzw; zeros where there is none."""

    @abc.abstractmethod
    def _make_expert(self, rng: np.random.Generator) -> Expert: ...

    def _pool_key(self) -> str:
        """File stem of the init-state pool; tasks sharing a scene still get their own pool."""
        return self.task.task_id.replace("/", "__")

    # ---- init states ----------------------------------------------------------------
    @property
    def init_states(self) -> InitStatePool:
        if self._pool is None:
            self._pool = load_or_generate(
                self._pool_key(),
                self.task.num_init_states,
                self.generate_init_state,
                self.model_signature(),
            )
        return self._pool

    def model_signature(self) -> str:
        """Names the state layout, so a pool saved for another model is never restored."""
        model = self.env.sim.model
        names = [model.joint(i).name for i in range(model.njnt)]
        return f"nq={model.nq};nv={model.nv};joints={','.join(names)}"

    def generate_init_state(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        """Deterministic initial state `index`: (flattened mujoco state, gripper action).

        Objects are placed from a seeded RNG, then physics settles for a few control steps
        with the arm holding still and the gripper open, as LIBERO's init files were made.
        """
        rng = np.random.default_rng([stable_seed(self._pool_key()), index])
        with preserved_global_rng():
            np.random.seed(int(rng.integers(2**31 - 1)))
            self.env.reset()
            self._randomize_scene(rng)
            self.env.sim.forward()
            self.robot.gripper.current_action = np.zeros_like(self.robot.gripper.current_action)
            hold = np.zeros(ACTION_DIM)
            hold[-1] = -1.0
            for _ in range(10):
                step_control(self.env, hold)
        state = np.array(self.env.sim.get_state().flatten(), dtype=np.float64)
        state[0] = 0.0  # time starts at zero on every restore
        return state, np.array(self.robot.gripper.current_action, dtype=np.float64)

    # ---- SimEnv ---------------------------------------------------------------------
    def reset(self, init_state_id: int, expert_seed: int | None = None) -> None:
        pool = self.init_states
        if not 0 <= int(init_state_id) < len(pool):
            raise ValueError(f"init_state_id: expected 0..{len(pool) - 1}, got {init_state_id}")
        self.restore_state(pool.states[init_state_id], pool.gripper_actions[init_state_id])
        self._init_state_id = int(init_state_id)
        seed = (
            stable_seed(self.task.task_id, "expert", init_state_id)
            if expert_seed is None
            else int(expert_seed)
        )
        self._expert_rng = np.random.default_rng(seed)
        self._expert = None  # planned lazily, from the state as it is at the first call

    def restore_state(self, state: np.ndarray, gripper_action: np.ndarray) -> None:
        """Reset robosuite's bookkeeping (controller, buffers), then restore the exact state."""
        with preserved_global_rng():
            self.env.reset()
        sim = self.env.sim
        sim.reset()  # zeroes warm starts, so the same state always gives the same rollout
        sim.set_state_from_flattened(np.asarray(state, dtype=np.float64))
        sim.forward()
        self.robot.gripper.current_action = np.array(gripper_action, dtype=np.float64)
        self.robot.controller.update(force=True)
        self.robot.controller.reset_goal()
        self._steps = 0

    def observe(self, render: bool = True) -> Observation:
        images: dict[str, np.ndarray] = {}
        if render:
            if not self.render_enabled:
                raise RuntimeError("observe(render=True) on an env made with render=False")
            images = self.render_cameras()
        return Observation(
            state=self.proprio_state(),
            instruction=self.task.instruction,
            images=images,
            features=self.features(),
            task_id=self.task.task_id,
            step=self._steps,
        )

    def render_cameras(self) -> dict[str, np.ndarray]:
        out = {}
        for key, cam in ROBOSUITE_CAMERAS.items():
            img = render_camera(self.env.sim, cam, self.camera_size, self.camera_size)
            # OpenGL rows start at the bottom; flip so the image is upright (all backends do this).
            out[key] = np.ascontiguousarray(img[::-1], dtype=np.uint8)
        return out

    def proprio_state(self) -> np.ndarray:
        sim = self.env.sim
        eef_pos = np.array(sim.data.site_xpos[self.robot.eef_site_id])
        quat_wxyz = np.array(sim.data.get_body_xquat(self.robot.robot_model.eef_name))
        quat_xyzw = np.roll(quat_wxyz, -1)
        grip = np.array([sim.data.qpos[i] for i in self.robot._ref_gripper_joint_pos_indexes])
        return np.concatenate([eef_pos, quat_xyzw_to_axis_angle(quat_xyzw), grip]).astype(
            np.float32
        )

    def features(self) -> np.ndarray:
        obj, tgt = self._feature_poses()
        feats = np.concatenate([obj, tgt]).astype(np.float32)
        assert feats.shape == (FEATURE_DIM,)
        return feats

    def step(self, action: np.ndarray) -> StepResult:
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (ACTION_DIM,):
            raise ValueError(f"action: expected shape ({ACTION_DIM},), got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError("action: contains NaN or inf")
        step_control(self.env, np.clip(a, -1.0, 1.0))
        self._steps += 1
        return StepResult(success=self.success(), info={"step": self._steps})

    def expert_action(self) -> np.ndarray:
        view = self.robot_view()
        if self._expert is None:
            self._expert = self._make_expert(self._expert_rng)
        return self._expert.act(view)

    def robot_view(self) -> RobotView:
        sim = self.env.sim
        return RobotView(
            eef_pos=np.array(sim.data.site_xpos[self.robot.eef_site_id]),
            eef_mat=np.array(sim.data.site_xmat[self.robot.eef_site_id]).reshape(3, 3),
            step=self._steps,
        )

    def close(self) -> None:
        make_render_current(self.env.sim)  # free our GL objects in our own context
        self.env.close()

    # ---- privileged helpers for predicates and experts --------------------------------
    def body_pos(self, body_id: int) -> np.ndarray:
        return np.array(self.env.sim.data.body_xpos[body_id])

    def body_quat_wxyz(self, body_id: int) -> np.ndarray:
        return np.array(self.env.sim.data.body_xquat[body_id])

    def pose7(self, body_id: int) -> np.ndarray:
        """pos + quat (x, y, z, w), robosuite's observation convention."""
        return np.concatenate([self.body_pos(body_id), np.roll(self.body_quat_wxyz(body_id), -1)])

    def grasping(self, obj: Any) -> bool:
        return bool(self.env._check_grasp(gripper=self.robot.gripper, object_geoms=obj))

    def touching(self, obj_a: Any, obj_b: Any) -> bool:
        return bool(self.env.check_contact(obj_a, obj_b))

    @property
    def steps(self) -> int:
        return self._steps

    @property
    def init_state_id(self) -> int:
        return self._init_state_id
