"""Member checkpoints: ``model.safetensors`` (weights + normalization buffers) + ``config.json``.

No pickle anywhere; loading rebuilds the module from the JSON config and copies the tensors
in, so save -> load is bit-exact.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file

from uqvla.policies.default.config import KIND, DefaultPolicyConfig
from uqvla.policies.default.model import DefaultPolicy

FORMAT_VERSION = 1
WEIGHTS = "model.safetensors"
CONFIG = "config.json"


def save_member(policy: DefaultPolicy, directory: str | Path) -> Path:
    """Write ``policy`` to ``directory`` (created if missing); returns the directory."""
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    tensors = {k: v.detach().cpu().contiguous() for k, v in policy.state_dict().items()}
    save_file(tensors, str(out / WEIGHTS), metadata={"kind": KIND})
    meta = {"kind": KIND, "format_version": FORMAT_VERSION, "config": policy.config.to_dict()}
    (out / CONFIG).write_text(json.dumps(meta, indent=2) + "\n")
    return out


def load_member(directory: str | Path, device: str | torch.device = "cpu") -> DefaultPolicy:
    """Load a member written by ``save_member``; returned in eval mode."""
    src = Path(directory)
    cfg_path = src / CONFIG
    if not cfg_path.is_file():
        raise FileNotFoundError(f"no {CONFIG} in member directory {src}")
    meta = json.loads(cfg_path.read_text())
    if meta.get("kind") != KIND:
        raise ValueError(f"{cfg_path}: kind is {meta.get('kind')!r}, expected {KIND!r}")
    if meta.get("format_version") != FORMAT_VERSION:
        raise ValueError(f"{cfg_path}: unsupported format_version {meta.get('format_version')!r}")
    policy = DefaultPolicy(DefaultPolicyConfig.from_dict(meta["config"]))
    state = load_file(str(src / WEIGHTS))
    policy.load_state_dict(state, strict=True)
    return policy.to(device).eval()
