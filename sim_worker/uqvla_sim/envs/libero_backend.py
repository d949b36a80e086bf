"""LIBERO (hf-libero 0.1.4) behind the SimEnv interface, with LeRobot's LIBERO conventions.

What a policy sees is what `lerobot.envs.libero.LiberoEnv` (lerobot 0.6.1) followed by its
`LiberoProcessorStep` gives, so a checkpoint fine-tuned with LeRobot on LeRobot's LIBERO
datasets runs here unchanged (tests/sim/test_sim_libero.py compares the two arrays):

- cameras `image` (agentview) and `image2` (robot0_eye_in_hand), the keys LeRobot's env and
  the HuggingFaceVLA/libero dataset use (`observation.images.image`, `...image2`), uint8
  H x W x 3, rotated 180 degrees from the raw OpenGL render (LeRobot flips H and W);
- state (8, float32): eef position, axis-angle of the eef quaternion computed in float32 as
  LeRobot's processor does, gripper finger qpos;
- actions 7-D OSC deltas + gripper (-1 open, +1 close), clipped to [-1, 1], 20 Hz;
- reset = LIBERO reset, `set_init_state(init_states[k])`, then 10 no-op settle steps
  ([0]*6 + [-1]); per-suite maximum steps are LeRobot's TASK_SUITE_MAX_STEPS.

Deliberate differences (none changes what the policy sees): cameras are rendered only when
`observe(render=True)` asks (LeRobot renders at every step), resets are soft (the model is not
rebuilt: LeRobot's `hard_reset=False`), and `features` carries privileged object poses for the
low-dim policy and the experts (LeRobot has no such key).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

from uqvla_client.types import Observation
from uqvla_sim.env_api import ACTION_DIM, FEATURE_DIM, StepResult, TaskSpec
from uqvla_sim.envs.libero_assets import (
    ASSETS_ENV_VAR,
    LiberoAssetsMissing,
    find_assets,
    install_hint,
    libero_package_dir,
    prepare_libero,
)
from uqvla_sim.envs.robosuite_base import (
    make_render_current,
    preserved_global_rng,
    render_camera,
)
from uqvla_sim.envs.robosuite_stepping import step_control

__all__ = [
    "LIBERO_CAMERAS",
    "LIBERO_SUITES",
    "LiberoAssetsMissing",
    "LiberoEnv",
    "find_assets",
    "libero_task_spec",
    "list_libero_tasks",
]

LIBERO_SUITES = ("libero_10", "libero_spatial", "libero_object", "libero_goal", "libero_90")
# Observation key -> robosuite camera, LeRobot's camera_name_mapping defaults.
LIBERO_CAMERAS = {"image": "agentview", "image2": "robot0_eye_in_hand"}
# lerobot.envs.libero.TASK_SUITE_MAX_STEPS (0.6.1); the test checks they agree.
MAX_STEPS = {
    "libero_spatial": 280,
    "libero_object": 280,
    "libero_goal": 300,
    "libero_10": 520,
    "libero_90": 400,
}
SETTLE_STEPS = 10  # LeRobot's num_steps_wait
SETTLE_ACTION = np.array([0, 0, 0, 0, 0, 0, -1], dtype=np.float64)  # get_libero_dummy_action
CAMERA_SIZES = (64, 84, 96, 128, 224, 256, 360)
# robosuite 1.4 samples observables at the FIRST physics substep of a control step (its
# Observable.update test is `sampling_timestep >= time_since_last_sample`), so what LeRobot's
# env reports after a step is the scene 2 ms into it, not at its end. We keep the kinematics of
# that moment and render from them on demand: the same pixels, without rendering every step.
_RENDER_ARRAYS = (
    "xpos", "xquat", "xmat", "xipos", "ximat", "geom_xpos", "geom_xmat", "site_xpos",
    "site_xmat", "cam_xpos", "cam_xmat", "light_xpos", "light_xdir", "wrap_xpos",
)  # fmt: skip
_STATE_OBSERVABLES = ("robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos")


def _task_names(suite: str) -> list[str]:
    """LIBERO's task order (task_order_index 0), read from its map without importing torch."""
    text = (libero_package_dir() / "benchmark" / "libero_suite_task_map.py").read_text()
    block = re.search(rf'"{suite}":\s*\[(.*?)\]', text, re.S)
    if block is None:
        raise ValueError(f"task_id: unknown LIBERO suite {suite!r}")
    return re.findall(r'"([^"]+)"', block.group(1))


def _language(bddl: Path) -> str:
    m = re.search(r"\(:language\s+([^)]*)\)", bddl.read_text())
    return m.group(1).strip() if m else bddl.stem.replace("_", " ")


def parse_task_id(task_id: str) -> tuple[str, int]:
    suite, _, idx = task_id.partition("/")
    if suite not in LIBERO_SUITES:
        raise ValueError(
            f"task_id: unknown LIBERO suite {suite!r} in {task_id!r}; "
            f"expected one of {', '.join(LIBERO_SUITES)}"
        )
    names = _task_names(suite)
    if not idx.isdigit() or not 0 <= int(idx) < len(names):
        raise ValueError(
            f"task_id: {task_id!r} has no task index {idx!r}; {suite} has tasks "
            f"{suite}/0 .. {suite}/{len(names) - 1}"
        )
    return suite, int(idx)


def task_name(task_id: str) -> str:
    suite, idx = parse_task_id(task_id)
    return _task_names(suite)[idx]


def bddl_path(task_id: str) -> Path:
    suite, _ = parse_task_id(task_id)
    return libero_package_dir() / "bddl_files" / suite / f"{task_name(task_id)}.bddl"


def _paraphrases(text: str) -> tuple[str, ...]:
    """Template rewordings of LIBERO's one instruction (it ships no paraphrases)."""
    return (f"please {text}", f"{text} now", f"can you {text}", f"your task: {text}")


def libero_task_spec(task_id: str) -> TaskSpec:
    suite, _ = parse_task_id(task_id)
    text = _language(bddl_path(task_id))
    return TaskSpec(
        task_id=task_id,
        instruction=text,
        paraphrases=_paraphrases(text),
        skill="libero",
        max_steps=MAX_STEPS[suite],
        num_init_states=50,
        suite="libero",
        split="pretrain" if suite == "libero_90" else "target",
    )


def list_libero_tasks() -> list[TaskSpec]:
    return [libero_task_spec(f"{s}/{i}") for s in LIBERO_SUITES for i in range(len(_task_names(s)))]


def load_libero_init_states(suite: str, name: str) -> np.ndarray:
    """LIBERO stores init states with torch.save; load them with weights_only (no arbitrary
    unpickling), allowing just the numpy array reconstructors."""
    import torch

    path = libero_package_dir() / "init_files" / suite / f"{name}.pruned_init"
    allowed = [
        (np._core.multiarray._reconstruct, "numpy.core.multiarray._reconstruct"),
        np.ndarray,
        (np.dtype, "numpy.dtype"),
        np.dtypes.Float64DType,
    ]
    with torch.serialization.safe_globals(allowed):
        states = torch.load(path, weights_only=True)
    return np.asarray(states, dtype=np.float64)


def lerobot_axis_angle(quat_xyzw: np.ndarray) -> np.ndarray:
    """LeRobot's LiberoProcessorStep._quat2axisangle, op for op in float32 torch, so the state
    is bit-identical to what a LeRobot-trained checkpoint saw."""
    import torch

    q = torch.from_numpy(np.asarray(quat_xyzw, dtype=np.float64)[None]).to(torch.float32)
    w = q[:, 3].clamp(-1.0, 1.0)
    den = torch.sqrt(torch.clamp(1.0 - w * w, min=0.0))
    out = torch.zeros((1, 3))
    mask = den > 1e-10
    if mask.any():
        angle = 2.0 * torch.acos(w[mask])
        axis = q[mask, :3] / den[mask].unsqueeze(1)
        out[mask] = axis * angle.unsqueeze(1)
    return out[0].numpy()


def _one_line_build_error(task_id: str, err: Exception) -> Exception:
    """A model that fails to load because a mesh/texture file is absent names the file."""
    text = str(err)
    m = re.search(r"(?:file|resource)[^'\"]*['\"]?([^'\"\s]+\.(?:obj|stl|msh|png|xml))", text)
    if m is None:
        return err
    return LiberoAssetsMissing(
        f"LIBERO assets: {task_id} needs {m.group(1)}, which is not in the asset folder "
        f"({find_assets()}); fix: {install_hint()} or set {ASSETS_ENV_VAR} to a complete folder"
    )


class LiberoEnv:
    """One LIBERO task. Cameras are rendered on demand only."""

    def __init__(self, task_id: str, *, camera_size: int = 128, render: bool = True) -> None:
        if camera_size not in CAMERA_SIZES:
            raise ValueError(
                f"camera_size: expected one of {'/'.join(map(str, CAMERA_SIZES))}, got {camera_size}"
            )
        self.task = libero_task_spec(task_id)
        suite, _ = parse_task_id(task_id)
        self.suite = suite
        self._name = task_name(task_id)
        prepare_libero()
        from libero.libero.envs.env_wrapper import ControlEnv

        self.camera_size = camera_size
        self.render_enabled = render
        self.init_states = load_libero_init_states(suite, self._name)
        with preserved_global_rng():
            try:
                # LIBERO's OffScreenRenderEnv is this with has_offscreen_renderer=True. Without
                # cameras no GL context is made: a LIBERO env then holds ~1.0 GB instead of
                # ~1.5 GB (measured on libero_object/0), which decides whether a worker's env
                # cache of 6 fits next to another worker's.
                self._env = ControlEnv(
                    has_renderer=False,
                    has_offscreen_renderer=render,
                    bddl_file_name=str(bddl_path(task_id)),
                    camera_heights=camera_size,
                    camera_widths=camera_size,
                    control_freq=20,
                    use_camera_obs=False,
                    hard_reset=False,
                )
            except (ValueError, FileNotFoundError, OSError) as e:
                raise _one_line_build_error(task_id, e) from None
            self._env.reset()
        self._sampled: dict[str, np.ndarray] = {}
        self._last_sample: object = None
        self._hook_observables()
        self._steps = 0
        self._init_state_id = -1
        self._expert: Any = None
        self._expert_seed = 0

    def _hook_observables(self) -> None:
        """Snapshot the render kinematics whenever robosuite samples its observables."""
        inner = self.env
        update = inner._update_observables
        probe = inner._observables["robot0_eef_pos"]

        def update_and_snapshot(force: bool = False) -> None:
            update(force)
            value = probe._current_observed_value
            if value is not self._last_sample:
                self._last_sample = value
                data = inner.sim.data
                self._sampled = {k: np.array(getattr(data, k)) for k in _RENDER_ARRAYS}

        inner._update_observables = update_and_snapshot

    @property
    def env(self) -> Any:
        """The robosuite env under LIBERO's wrapper (privileged state for experts)."""
        return self._env.env

    @property
    def sim(self) -> Any:
        return self._env.env.sim

    def reset(self, init_state_id: int, expert_seed: int | None = None) -> None:
        if not 0 <= int(init_state_id) < len(self.init_states):
            raise ValueError(
                f"init_state_id: expected 0..{len(self.init_states) - 1}, got {init_state_id}"
            )
        with preserved_global_rng():
            self._env.reset()  # soft: mj_resetData, so warm starts are zero every time
            # A soft reset keeps the gripper's accumulated command; a hard reset (LeRobot's
            # default) starts it at zero, so zero it for the same settle.
            gripper = self.env.robots[0].gripper
            gripper.current_action = np.zeros_like(gripper.current_action)
            self._env.set_init_state(self.init_states[init_state_id])
            for _ in range(SETTLE_STEPS):
                step_control(self.env, SETTLE_ACTION)
        self._steps = 0
        self._init_state_id = int(init_state_id)
        self._expert_seed = int(init_state_id if expert_seed is None else expert_seed)
        self._expert = None  # planned lazily from the settled scene

    def render_cameras(self) -> dict[str, np.ndarray]:
        data = self.sim.data
        now = {k: np.array(getattr(data, k)) for k in self._sampled}
        try:
            for k, v in self._sampled.items():
                getattr(data, k)[...] = v
            out = {}
            for key, cam in LIBERO_CAMERAS.items():
                img = render_camera(self.sim, cam, self.camera_size, self.camera_size)
                # Raw OpenGL rows are bottom-up; LeRobot's LIBERO processor flips H and W.
                out[key] = np.ascontiguousarray(img[::-1, ::-1], dtype=np.uint8)
        finally:
            for k, v in now.items():
                getattr(data, k)[...] = v
        return out

    def proprio_state(self) -> np.ndarray:
        """LeRobot's 8-D state from robosuite's sampled observables (see _RENDER_ARRAYS)."""
        obs = self.env._observables
        pos, quat_xyzw, grip = (
            np.asarray(obs[k].obs, dtype=np.float64) for k in _STATE_OBSERVABLES
        )
        return np.concatenate(
            [pos.astype(np.float32), lerobot_axis_angle(quat_xyzw), grip.astype(np.float32)]
        )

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

    def features(self) -> np.ndarray:
        """Poses (pos + quat xyzw) of the first two objects of interest named by the BDDL."""
        out = np.zeros(FEATURE_DIM)
        for k, name in enumerate(list(self._env.obj_of_interest)[:2]):
            obj = self.env.objects_dict.get(name) or self.env.fixtures_dict.get(name)
            if obj is None:
                continue
            body = self.sim.model.body_name2id(obj.root_body)
            pos = self.sim.data.body_xpos[body]
            quat = np.roll(self.sim.data.body_xquat[body], -1)
            out[7 * k : 7 * k + 7] = np.concatenate([pos, quat])
        return out.astype(np.float32)

    def step(self, action: np.ndarray) -> StepResult:
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (ACTION_DIM,):
            raise ValueError(f"action: expected shape ({ACTION_DIM},), got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError("action: contains NaN or inf")
        step_control(self.env, np.clip(a, -1.0, 1.0))
        self._steps += 1
        return StepResult(success=self.success(), info={"step": self._steps})

    def success(self) -> bool:
        return bool(self._env.check_success())

    def goal_state(self) -> list[list[str]]:
        """The BDDL goal, e.g. [['on', 'akita_black_bowl_1', 'plate_1']]."""
        return [list(g) for g in self.env.parsed_problem["goal_state"]]

    def expert_action(self) -> np.ndarray:
        if self._expert is None:
            from uqvla_sim.envs.libero_experts import make_libero_expert

            self._expert = make_libero_expert(self, np.random.default_rng(self._expert_seed))
        return self._expert.act(self.robot_view())

    def robot_view(self):
        from uqvla_sim.envs.experts import RobotView

        robot = self.env.robots[0]
        return RobotView(
            eef_pos=np.array(self.sim.data.site_xpos[robot.eef_site_id]),
            eef_mat=np.array(self.sim.data.site_xmat[robot.eef_site_id]).reshape(3, 3),
            step=self._steps,
        )

    @property
    def steps(self) -> int:
        return self._steps

    @property
    def init_state_id(self) -> int:
        return self._init_state_id

    def close(self) -> None:
        make_render_current(self.sim)  # free our GL objects in our own context
        self._env.close()
