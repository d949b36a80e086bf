"""Fine-tune a SmolVLA member for one acquisition round (docs/method.md §5), LeRobot-native.

Warm start from the member's checkpoint; every training sample picks D_pre with probability
lambda or the acquired demonstrations D_new^(<=r) with 1 - lambda, then a uniform frame
(``uqvla.training.sampler.ReplayMixtureSampler``, shared with the default policy). Frames
come from real LeRobotDataset folders (local roots only) with the action chunk attached by
LeRobot's ``delta_timestamps`` (``action_is_pad`` marks chunk steps past an episode's end);
the loss is LeRobot's own ``SmolVLAPolicy.forward`` after its preprocessor. AdamW + cosine
schedule with warm-up, re-created every call. The result is written as a relocatable LeRobot
checkpoint the service reloads (``uqvla.policies.lerobot.checkpoint``).

Normalization statistics are kept from the warm-start checkpoint (those of D_pre): changing
them between rounds would silently shift what the existing weights mean.
"""

from __future__ import annotations

import json
import math
import shutil
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import default_collate
from tqdm.auto import tqdm

from uqvla.ensemble import write_manifest
from uqvla.policies.lerobot.checkpoint import load_smolvla_checkpoint, save_smolvla_checkpoint
from uqvla.policies.lerobot.member import KIND, MEMBER_OPTIONS_FILE
from uqvla.training.sampler import ReplayMixtureSampler
from uqvla.training.schedule import make_optimizer
from uqvla_client.dataset_keys import ACTION


@dataclass(frozen=True)
class FinetuneConfig:
    """Paper values: 4,000 steps, batch 32, 200 warm-up steps, lambda = 0.5."""

    steps: int = 4000
    batch_size: int = 32
    lr: float = 1e-4
    weight_decay: float = 1e-10
    warmup_steps: int = 200
    grad_clip_norm: float = 10.0
    lam: float = 0.5
    seed: int = 0

    def __post_init__(self) -> None:
        if self.steps < 1 or self.batch_size < 1:
            raise ValueError("steps and batch_size must be >= 1")
        if not 0.0 <= self.lam <= 1.0:
            raise ValueError(f"lam must be in [0, 1], got {self.lam}")


@dataclass(frozen=True)
class Episodes:
    """Some episodes of a LeRobotDataset folder, their frames in the order given here.

    The controller names its training episodes by key (demo / query id, in manifest order),
    not by episode index, which depends on which worker published first: rows in key order
    make the same demonstrations give the same weights."""

    root: str | Path
    indices: tuple[int, ...]


class _Rows:
    """Frames of ``dataset`` at the given rows (the chunk still attached by LeRobot)."""

    def __init__(self, dataset, rows: np.ndarray) -> None:
        self.dataset = dataset
        self.rows = rows

    def __len__(self) -> int:
        return len(self.rows)

    def __getitem__(self, row: int) -> dict:
        return self.dataset[int(self.rows[row])]


def _open_source(source: str | Path | Episodes, chunk_size: int):
    """A whole dataset folder, or the rows of some of its episodes in the given order."""
    if not isinstance(source, Episodes):
        return _open_dataset(source, chunk_size)
    dataset = _open_dataset(source.root, chunk_size)
    episodes = dataset.meta.episodes
    rows = [
        np.arange(episodes[i]["dataset_from_index"], episodes[i]["dataset_to_index"])
        for i in source.indices
    ]
    return _Rows(dataset, np.concatenate(rows) if rows else np.zeros(0, np.int64))


def _open_dataset(root: str | Path, chunk_size: int):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = Path(root)
    if not (root / "meta" / "info.json").is_file():
        raise FileNotFoundError(f"{root}: not a LeRobotDataset folder (no meta/info.json)")
    # The repo id is only a label here: root exists, so nothing is fetched from the hub.
    # video_backend="pyav": uqvla datasets store images, never videos (docs/architecture.md
    # "Dataset layout"), so the (optional, often unloadable) torchcodec backend is not probed.
    kw = {"repo_id": f"local/{root.name}", "root": root, "video_backend": "pyav"}
    fps = LeRobotDataset(**kw).fps
    return LeRobotDataset(**kw, delta_timestamps={ACTION: [i / fps for i in range(chunk_size)]})


class _Pool:
    """Several datasets addressed as one row range (all acquired demonstrations so far)."""

    def __init__(self, datasets: Sequence) -> None:
        self.datasets = list(datasets)
        self.offsets = np.cumsum([0] + [len(d) for d in self.datasets])

    def __len__(self) -> int:
        return int(self.offsets[-1])

    def __getitem__(self, row: int) -> dict:
        k = int(np.searchsorted(self.offsets, row, side="right") - 1)
        return self.datasets[k][int(row - self.offsets[k])]


def finetune_smolvla(
    member_dir: str | Path,
    out_dir: str | Path,
    pre_roots: Sequence[str | Path | Episodes],
    new_roots: Sequence[str | Path | Episodes] = (),
    config: FinetuneConfig = FinetuneConfig(),
    *,
    device: str | torch.device = "cpu",
    progress: bool = True,
) -> dict[str, list[float]]:
    """One round: warm-start ``member_dir``, train on the replay mixture, write ``out_dir``.

    pre_roots / new_roots: dataset folders, or :class:`Episodes` of them. The member's
    options (``uqvla_member.json``: camera map, interface) carry over to ``out_dir``.
    Returns {"loss": per-step losses, "lr": per-step learning rates}.
    """
    loaded = load_smolvla_checkpoint(member_dir, device=device)
    policy, pre = loaded.policy, loaded.preprocessor
    chunk = int(policy.config.chunk_size)
    pre_pool = _Pool([_open_source(r, chunk) for r in pre_roots])
    new_pool = _Pool([_open_source(r, chunk) for r in new_roots])
    sampler = ReplayMixtureSampler(len(pre_pool), len(new_pool), config.lam, config.seed)
    optimizer, scheduler = make_optimizer(
        policy, config.lr, config.weight_decay, config.warmup_steps, config.steps
    )
    trainable = [p for p in policy.parameters() if p.requires_grad]
    history: dict[str, list[float]] = {"loss": [], "lr": []}
    policy.train()
    with torch.random.fork_rng(devices=[]):  # flow noise / time draws: seeded, caller RNG intact
        torch.manual_seed(config.seed)
        for _ in tqdm(range(config.steps), desc="smolvla finetune", disable=not progress):
            rows = sampler.sample(config.batch_size)
            items = [
                pre_pool[int(r)] if r < len(pre_pool) else new_pool[int(r) - len(pre_pool)]
                for r in rows
            ]
            batch = pre(default_collate(items))
            batch = {
                k: (v.to(device) if isinstance(v, torch.Tensor) else v) for k, v in batch.items()
            }
            loss, _ = policy.forward(batch)
            if not math.isfinite(loss.item()):
                raise FloatingPointError(f"non-finite SmolVLA loss {loss.item()}")
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(trainable, config.grad_clip_norm)
            optimizer.step()
            scheduler.step()
            history["loss"].append(float(loss.item()))
            history["lr"].append(float(scheduler.get_last_lr()[0]))
    policy.eval()
    save_smolvla_checkpoint(policy, pre, loaded.postprocessor, out_dir, vlm_dir=loaded.vlm_dir)
    options = Path(member_dir) / MEMBER_OPTIONS_FILE
    if options.is_file():
        shutil.copyfile(options, Path(out_dir) / MEMBER_OPTIONS_FILE)
    return history


def finetune_smolvla_ensemble(
    ensemble_dir: str | Path,
    out_dir: str | Path,
    pre_roots: Sequence[str | Path],
    new_roots: Sequence[str | Path] = (),
    config: FinetuneConfig = FinetuneConfig(),
    *,
    version: str,
    device: str | torch.device = "cpu",
    progress: bool = True,
) -> dict[str, list[list[float]]]:
    """One controller round for an ensemble of SmolVLA members.

    Member i warm-starts from its own previous checkpoint and trains with seed
    ``config.seed + i`` (its own data order and flow noise), as in docs/method.md §5. Writes
    ``out_dir/member_i`` and, last and atomically, ``out_dir/ensemble.json`` with ``version``,
    so the service can reload ``out_dir`` (``POST /v1/admin/reload``).
    """
    src = Path(ensemble_dir)
    manifest = json.loads((src / "ensemble.json").read_text())
    entries = manifest.get("members") or []
    if not entries or any(e.get("kind") != KIND for e in entries):
        raise ValueError(f"{src / 'ensemble.json'}: every member must have kind {KIND!r}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    history: dict[str, list[list[float]]] = {"loss": [], "lr": []}
    new_entries = []
    for i, entry in enumerate(entries):
        cfg = replace(config, seed=config.seed + i)
        h = finetune_smolvla(
            src / entry["path"],
            out / f"member_{i}",
            pre_roots,
            new_roots,
            cfg,
            device=device,
            progress=progress,
        )
        history["loss"].append(h["loss"])
        history["lr"].append(h["lr"])
        new_entries.append({"kind": KIND, "path": f"member_{i}"})
    write_manifest(out, version, new_entries)
    return history
