"""Pretraining and per-round fine-tuning of the ensemble (METHOD.md §5), on uqvla.training.

Ensemble folders are written to a temp folder and renamed into place, so a folder that exists
under its final name is complete; a killed training step is simply redone (training is
deterministic for the same data, seeds and thread count).
"""

from __future__ import annotations

import os
import shutil
import time
from pathlib import Path

from uqvla.controller.atomic import read_json, write_json
from uqvla.controller.config import ExperimentConfig
from uqvla.ensemble import load_ensemble, save_ensemble
from uqvla.policies.default import DefaultPolicyConfig
from uqvla.training import FrameTable, TrainConfig, train_ensemble

ACTION_DIM = 7
STATE_DIM = 8
FEATURE_DIM = 14  # uqvla_sim.env_api.FEATURE_DIM (not imported: keeps this free of robosuite)


def policy_config(config: ExperimentConfig) -> DefaultPolicyConfig:
    p = config.policy
    return DefaultPolicyConfig(
        chunk_len=p.chunk_len,
        action_dim=ACTION_DIM,
        model_action_dim=ACTION_DIM,
        state_dim=STATE_DIM,
        cameras=tuple(p.cameras),
        image_size=(p.image_size, p.image_size),
        feature_dim=FEATURE_DIM if p.use_features else 0,
        context_dim=p.context_dim,
        cnn_channels=tuple(p.cnn_channels),
        hidden_dim=p.hidden_dim,
        num_blocks=p.num_blocks,
    )


def _train_config(config: ExperimentConfig, steps: int, seed: int) -> TrainConfig:
    t = config.training
    return TrainConfig(
        steps=steps,
        batch_size=t.batch_size,
        lr=t.lr,
        warmup_steps=min(t.warmup_steps, steps),
        lam=t.lam,
        seed=seed,
        num_threads=t.threads,
        progress=True,
    )


TRAINING_INFO = "training.json"


def _write_atomically(members, path: Path, version: str, info: dict) -> dict:
    """Members + their training record into a temp folder, then one rename into place."""
    tmp = path.parent / f".{path.name}.tmp-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    save_ensemble(members, tmp, version=version)
    write_json(tmp / TRAINING_INFO, info)
    os.rename(tmp, path)  # the final name appears only once every member is on disk
    return info


def _reuse(path: Path) -> dict | None:
    """A complete ensemble folder from a run killed before its stage marker was written."""
    if not (path / "ensemble.json").is_file():
        return None
    return (read_json(path / TRAINING_INFO) or {}) | {"reused": True}


def pretrain(
    config: ExperimentConfig, pre: FrameTable, out: Path, version: str, seed: int, members: int
) -> dict:
    """Pi_0: M members from different init/data-order seeds on D_pre (eq. 14 with D_new empty)."""
    if (done := _reuse(out)) is not None:
        return done
    start = time.perf_counter()
    ms, results = train_ensemble(
        pre,
        None,
        policy_config=policy_config(config),
        train_config=_train_config(config, config.training.pretrain_steps, seed * 1000),
        num_members=members,
    )
    return _write_atomically(
        ms,
        out,
        version,
        {
            "version": version,
            "steps": config.training.pretrain_steps,
            "final_loss": [r.final_loss for r in results],
            "seconds": time.perf_counter() - start,
            "frames": len(pre),
        },
    )


def finetune(
    config: ExperimentConfig,
    previous: Path,
    pre: FrameTable,
    new: FrameTable | None,
    out: Path,
    version: str,
    seed: int,
) -> dict:
    """Warm-start every member from its previous weights; optimizer + schedule are new."""
    if (done := _reuse(out)) is not None:
        return done
    start = time.perf_counter()
    init = list(load_ensemble(previous).members)
    ms, results = train_ensemble(
        pre,
        new,
        train_config=_train_config(config, config.training.finetune_steps, seed),
        num_members=len(init),
        init=init,  # type: ignore[arg-type]
    )
    return _write_atomically(
        ms,
        out,
        version,
        {
            "version": version,
            "steps": config.training.finetune_steps,
            "batch_size": config.training.batch_size,
            "lam": config.training.lam,
            "seed": seed,
            "final_loss": [r.final_loss for r in results],
            "seconds": time.perf_counter() - start,
            "pre_frames": len(pre),
            "new_frames": 0 if new is None else len(new),
        },
    )
