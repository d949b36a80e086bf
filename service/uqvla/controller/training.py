"""Pretraining and per-round fine-tuning of the ensemble (docs/method.md §5), on uqvla.training.

Each member trains as its own job (``member_training``); the ensemble folder is assembled from
the published members in a temp folder and renamed into place, so a folder that exists under
its final name is complete; a killed training step is redone from the members already
published (training is deterministic for the same data, seeds and thread count).
"""

from __future__ import annotations

import os
import shutil
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from uqvla.controller.atomic import read_json, write_json
from uqvla.controller.config import ExperimentConfig
from uqvla.controller.member_training import member_dir, member_jobs, run_member_jobs
from uqvla.ensemble import write_manifest
from uqvla.policies.default import DefaultPolicyConfig
from uqvla.training import TrainConfig
from uqvla_client.conventions import interface_for_suite
from uqvla_sim.jobs import CallJob, JobResult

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
        # served in ModelInfo: the suite's conventions and the run's re-planning horizon
        # (execute_steps 0 runs the whole chunk)
        interface=interface_for_suite(config.suite, config.evaluation.execute_steps or p.chunk_len),
    )


def train_config(config: ExperimentConfig, steps: int, seed: int) -> TrainConfig:
    t = config.training
    return TrainConfig(
        steps=steps,
        batch_size=t.batch_size,
        lr=t.lr,
        warmup_steps=min(t.warmup_steps, steps),
        lam=t.lam,
        seed=seed,
        num_threads=t.threads,
        fused_optimizer=t.fused_optimizer,
        progress=True,
    )


TRAINING_INFO = "training.json"
RunJobs = Callable[[Sequence[CallJob], str], dict[str, JobResult]]


def _reuse(path: Path) -> dict | None:
    """A complete ensemble folder from a run killed before its stage marker was written."""
    if not (path / "ensemble.json").is_file():
        return None
    return (read_json(path / TRAINING_INFO) or {}) | {"reused": True}


def _train(
    config: ExperimentConfig,
    out: Path,
    version: str,
    *,
    members: int,
    steps: int,
    seed: int,
    pre: dict,
    new: dict | None,
    init: Path | None,
    run: RunJobs | None,
) -> tuple[list[dict], float]:
    """Every member trained (as executor jobs, or inline) into the staging folder, then the
    ensemble folder assembled from them with one rename: a folder under its final name is
    complete, and members published before a kill are reused."""
    start = time.perf_counter()
    staging = out.parent / f".{out.name}.staging"
    staging.mkdir(parents=True, exist_ok=True)
    jobs = member_jobs(
        config.model_dump(mode="json"),
        version=version,
        members=members,
        steps=steps,
        seed=seed,
        pre=pre,
        new=new,
        init=init,
        staging=staging,
        gpus_per_member=config.executor.gpus_per_member,
    )
    records = run_member_jobs(jobs, config.training.parallel_members, run, f"train {version}")
    return records, time.perf_counter() - start


def _assemble(staging: Path, out: Path, version: str, records: list[dict], info: dict) -> dict:
    tmp = out.parent / f".{out.name}.tmp-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    entries = []
    for i, record in enumerate(records):
        src = member_dir(staging, i)
        os.rename(src, tmp / src.name)
        entries.append({"kind": record["kind"], "path": src.name})
    write_json(tmp / TRAINING_INFO, info)
    write_manifest(tmp, version, entries)
    os.rename(tmp, out)  # the final name appears only once every member is on disk
    shutil.rmtree(staging, ignore_errors=True)
    return info


def pretrain(
    config: ExperimentConfig,
    pre: dict,
    out: Path,
    version: str,
    seed: int,
    members: int,
    run: RunJobs | None = None,
) -> dict:
    """Pi_0: M members from different init/data-order seeds on D_pre (eq. 14 with D_new empty);
    SmolVLA members all start from policy.checkpoint and differ by their data-order seeds.

    pre: {"root", "keys", "column"} of D_pre (see member_training.train_member_job)."""
    if (done := _reuse(out)) is not None:
        return done
    steps = config.training.pretrain_steps
    records, seconds = _train(
        config,
        out,
        version,
        members=members,
        steps=steps,
        seed=seed * 1000,
        pre=pre,
        new=None,
        init=None,
        run=run,
    )
    info = {
        "version": version,
        "steps": steps,
        "final_loss": [r["final_loss"] for r in records],
        "seconds": seconds,
        "member_train_s": [r["train_s"] for r in records],
        "frames": records[0]["pre_frames"],
    }
    return _assemble(out.parent / f".{out.name}.staging", out, version, records, info)


def finetune(
    config: ExperimentConfig,
    previous: Path,
    pre: dict,
    new: dict | None,
    out: Path,
    version: str,
    seed: int,
    run: RunJobs | None = None,
) -> dict:
    """Warm-start every member from its previous weights; optimizer + schedule are new."""
    if (done := _reuse(out)) is not None:
        return done
    members = len(read_json(Path(previous) / "ensemble.json")["members"])
    steps = config.training.finetune_steps
    records, seconds = _train(
        config,
        out,
        version,
        members=members,
        steps=steps,
        seed=seed,
        pre=pre,
        new=new,
        init=Path(previous),
        run=run,
    )
    info = {
        "version": version,
        "steps": steps,
        "batch_size": config.training.batch_size,
        "lam": config.training.lam,
        "seed": seed,
        "final_loss": [r["final_loss"] for r in records],
        "seconds": seconds,
        "member_train_s": [r["train_s"] for r in records],
        "pre_frames": records[0]["pre_frames"],
        "new_frames": records[0]["new_frames"],
    }
    return _assemble(out.parent / f".{out.name}.staging", out, version, records, info)
