"""LIBERO (hf-libero 0.1.4) behind the SimEnv interface: its BDDL files, its init states, its
OffScreenRenderEnv, and our observation format (same cameras, flip, state and features).

hf-libero ships the BDDL files and init states but not the meshes/textures its scenes need.
They cannot be downloaded here, so every entry point first checks for them and raises
`LiberoAssetsMissing` saying what is missing and how to install it (docs/experts.md,
section "LIBERO assets"). The task catalog itself (ids, instructions) needs no assets.
"""

from __future__ import annotations

import importlib.util
import os
import re
from pathlib import Path
from typing import Any

import numpy as np

from uqvla_client.types import Observation
from uqvla_sim.env_api import ACTION_DIM, FEATURE_DIM, StepResult, TaskSpec
from uqvla_sim.envs.geometry import quat_xyzw_to_axis_angle
from uqvla_sim.envs.robosuite_base import ROBOSUITE_CAMERAS, preserved_global_rng

LIBERO_SUITES = ("libero_10", "libero_spatial", "libero_object", "libero_goal", "libero_90")
# The folders hf-libero itself checks for before it would download (download_utils).
ASSET_SUBDIRS = (
    "articulated_objects",
    "stable_scanned_objects",
    "turbosquid_objects",
    "stable_hope_objects",
    "scenes",
)
ASSETS_ENV_VAR = "UQVLA_LIBERO_ASSETS"
HF_ASSETS_REPO = "lerobot/libero-assets"
MAX_STEPS = {
    "libero_10": 520,
    "libero_90": 400,
    "libero_spatial": 220,
    "libero_object": 280,
    "libero_goal": 300,
}


class LiberoAssetsMissing(RuntimeError):
    """LIBERO's meshes/textures are not installed (hf-libero does not ship them)."""


def libero_package_dir() -> Path:
    spec = importlib.util.find_spec("libero")
    if spec is None or not spec.submodule_search_locations:
        raise LiberoAssetsMissing(
            "LIBERO backend: the `hf-libero` package is not installed (pip install hf-libero==0.1.4)"
        )
    return Path(next(iter(spec.submodule_search_locations))) / "libero"


def candidate_asset_dirs() -> list[Path]:
    dirs = []
    if os.environ.get(ASSETS_ENV_VAR):
        dirs.append(Path(os.environ[ASSETS_ENV_VAR]).expanduser())
    dirs.append(libero_package_dir() / "assets")  # where hf-libero looks first
    dirs.append(Path.home() / ".cache" / "libero" / "assets")  # where it would download to
    return dirs


def find_assets() -> Path:
    """The first asset folder holding every subfolder LIBERO's scenes load, or raise."""
    report = []
    for d in candidate_asset_dirs():
        missing = [s for s in ASSET_SUBDIRS if not (d / s).is_dir()]
        if not missing:
            return d
        report.append(f"  {d}: " + ("missing" if not d.exists() else f"lacks {', '.join(missing)}"))
    raise LiberoAssetsMissing(
        "LIBERO assets (meshes and textures) are not installed; hf-libero ships only BDDL files "
        "and init states. Checked:\n"
        + "\n".join(report)
        + f"\nInstall them on a machine with network access: `huggingface-cli download {HF_ASSETS_REPO} "
        "--repo-type dataset --local-dir ~/.cache/libero/assets` (or copy `libero/libero/assets` from "
        f"the LIBERO GitHub repository), then set {ASSETS_ENV_VAR}=<that folder>. "
        'See docs/experts.md, section "LIBERO assets".'
    )


def _ensure_config() -> None:
    """hf-libero asks for a config path on stdin at import time when ~/.libero/config.yaml is
    absent; write a default one (pointing at the package's own folders) instead."""
    cfg_dir = Path(os.environ.get("LIBERO_CONFIG_PATH", Path.home() / ".libero"))
    if (cfg_dir / "config.yaml").exists():
        return
    root = libero_package_dir()
    cfg_dir = (
        Path(os.environ.get("UQVLA_SIM_CACHE", Path.home() / ".cache" / "uqvla_sim")) / "libero"
    )
    cfg_dir.mkdir(parents=True, exist_ok=True)
    lines = {
        "benchmark_root": root,
        "bddl_files": root / "bddl_files",
        "init_states": root / "init_files",
        "datasets": root.parent / "datasets",
        "assets": root / "assets",
    }
    (cfg_dir / "config.yaml").write_text("".join(f"{k}: {v}\n" for k, v in lines.items()))
    os.environ["LIBERO_CONFIG_PATH"] = str(cfg_dir)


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


def _parse(task_id: str) -> tuple[str, int]:
    suite, _, idx = task_id.partition("/")
    if suite not in LIBERO_SUITES or not idx.isdigit():
        raise ValueError(f"task_id: expected '<{'|'.join(LIBERO_SUITES)}>/<n>', got {task_id!r}")
    names = _task_names(suite)
    if not 0 <= int(idx) < len(names):
        raise ValueError(f"task_id: {suite} has tasks 0..{len(names) - 1}, got {idx}")
    return suite, int(idx)


def _paraphrases(text: str) -> tuple[str, ...]:
    """Template rewordings of LIBERO's one instruction (it ships no paraphrases)."""
    return (f"please {text}", f"{text} now", f"can you {text}", f"your task: {text}")


def libero_task_spec(task_id: str) -> TaskSpec:
    suite, idx = _parse(task_id)
    name = _task_names(suite)[idx]
    text = _language(libero_package_dir() / "bddl_files" / suite / f"{name}.bddl")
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


class LiberoEnv:
    """One LIBERO task. Cameras are rendered on demand, exactly as for the robosuite suites."""

    def __init__(self, task_id: str, *, camera_size: int = 128, render: bool = True) -> None:
        self.task = libero_task_spec(task_id)
        suite, idx = _parse(task_id)
        self._name = _task_names(suite)[idx]
        assets = find_assets()
        _ensure_config()
        import libero.libero as libero_root

        libero_root._assets_path_cache = str(assets)  # never let it try the network
        from libero.libero.envs import OffScreenRenderEnv

        self.camera_size = camera_size
        self.render_enabled = render
        self.init_states = load_libero_init_states(suite, self._name)
        bddl = libero_package_dir() / "bddl_files" / suite / f"{self._name}.bddl"
        with preserved_global_rng():
            self._env = OffScreenRenderEnv(
                bddl_file_name=str(bddl),
                camera_heights=camera_size,
                camera_widths=camera_size,
                use_camera_obs=False,
                hard_reset=False,
            )
            self._env.reset()
        self._steps = 0

    @property
    def env(self) -> Any:
        return self._env.env

    def reset(self, init_state_id: int, expert_seed: int | None = None) -> None:
        if not 0 <= int(init_state_id) < len(self.init_states):
            raise ValueError(
                f"init_state_id: expected 0..{len(self.init_states) - 1}, got {init_state_id}"
            )
        with preserved_global_rng():
            self._env.reset()
        self.env.sim.reset()
        self._env.set_init_state(self.init_states[init_state_id])
        robot = self.env.robots[0]
        robot.gripper.current_action = np.zeros_like(robot.gripper.current_action)
        robot.controller.update(force=True)
        robot.controller.reset_goal()
        self._steps = 0

    def observe(self, render: bool = True) -> Observation:
        sim, robot = self.env.sim, self.env.robots[0]
        images = {}
        if render:
            if not self.render_enabled:
                raise RuntimeError("observe(render=True) on an env made with render=False")
            for key, cam in ROBOSUITE_CAMERAS.items():
                img = sim.render(camera_name=cam, width=self.camera_size, height=self.camera_size)
                images[key] = np.ascontiguousarray(img[::-1], dtype=np.uint8)
        quat_xyzw = np.roll(np.array(sim.data.get_body_xquat(robot.robot_model.eef_name)), -1)
        grip = np.array([sim.data.qpos[i] for i in robot._ref_gripper_joint_pos_indexes])
        state = np.concatenate(
            [sim.data.site_xpos[robot.eef_site_id], quat_xyzw_to_axis_angle(quat_xyzw), grip]
        )
        return Observation(
            state=state.astype(np.float32),
            instruction=self.task.instruction,
            images=images,
            features=self._features(),
            task_id=self.task.task_id,
            step=self._steps,
        )

    def _features(self) -> np.ndarray:
        """Poses of the first two objects of interest named by the BDDL goal."""
        out = np.zeros(FEATURE_DIM)
        names = list(self._env.obj_of_interest)[:2]
        for k, name in enumerate(names):
            obj = self.env.objects_dict.get(name) or self.env.fixtures_dict.get(name)
            if obj is None:
                continue
            body = self.env.sim.model.body_name2id(obj.root_body)
            pos = self.env.sim.data.body_xpos[body]
            quat = np.roll(self.env.sim.data.body_xquat[body], -1)
            out[7 * k : 7 * k + 7] = np.concatenate([pos, quat])
        return out.astype(np.float32)

    def step(self, action: np.ndarray) -> StepResult:
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (ACTION_DIM,):
            raise ValueError(f"action: expected shape ({ACTION_DIM},), got {a.shape}")
        self._env.step(np.clip(a, -1.0, 1.0))
        self._steps += 1
        return StepResult(success=self.success(), info={"step": self._steps})

    def success(self) -> bool:
        return bool(self._env.check_success())

    def expert_action(self) -> np.ndarray:
        raise NotImplementedError(
            "expert_action: LIBERO tasks have no scripted expert; use LIBERO's human demonstrations"
        )

    def close(self) -> None:
        self._env.close()
