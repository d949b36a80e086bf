"""Member training as executor jobs: the same bytes as the serial loop, one result after a kill.

Real LeRobotDataset folders, real spawned worker processes (the local executor), real
safetensors files; a tiny low-dim policy keeps each member to a second or two of training.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from uqvla.controller.config import ExperimentConfig
from uqvla.controller.datasets import ordered_table
from uqvla.controller.training import finetune, policy_config, pretrain, train_config
from uqvla.controller.workers import TRAINING_PRELOAD, Workers
from uqvla.ensemble import load_ensemble
from uqvla.testing import faults
from uqvla.training import train_ensemble
from uqvla_client.types import Observation
from uqvla_sim.dataset import Demonstration, DemonstrationWriter
from uqvla_sim.executor import LocalProcessExecutor, fork_server

CONFIG = {
    "name": "members",
    "target_tasks": ["t/a", "t/b"],
    "arms": [{"name": "random", "strategy": "random"}],
    "policy": {"chunk_len": 4, "cameras": [], "context_dim": 16, "hidden_dim": 32},
    "training": {"pretrain_steps": 30, "finetune_steps": 20, "batch_size": 8, "warmup_steps": 5},
    "executor": {"workers": 1},
}


def _config(**training) -> ExperimentConfig:
    return ExperimentConfig.model_validate(CONFIG | {"training": CONFIG["training"] | training})


def _dataset(root: Path, keys: list[str], column: str, shift: float) -> dict:
    writer = DemonstrationWriter(root)
    rng = np.random.default_rng(int(shift * 10))
    for i, key in enumerate(keys):
        ids = {"demo_id": key} if column == "demo_id" else {"query_id": key, "demo_id": key}
        demo = Demonstration(task="lift the cube", task_id="t/a", init_state_id=i, **ids)
        for _ in range(12):
            obs = Observation(
                state=rng.normal(shift, 1, 8).astype(np.float32),
                features=rng.normal(0, 1, 14).astype(np.float32),
            )
            demo.add(obs, rng.normal(shift, 0.5, 7).astype(np.float32))
        writer.append(demo)
    return {"root": str(root), "keys": keys, "column": column}


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> dict:
    base = tmp_path_factory.mktemp("members")
    return {
        "pre": _dataset(base / "d_pre", ["p2", "p0", "p1"], "demo_id", 0.0),
        "new": _dataset(base / "d_new", ["q1", "q0"], "query_id", 1.0),
    }


def _parent_pid(pid: int) -> int:
    status = Path(f"/proc/{pid}/status").read_text()
    return int(next(line for line in status.splitlines() if line.startswith("PPid:")).split()[1])


def _tensors(ensemble_dir: Path) -> list[bytes]:
    return [
        (ensemble_dir / f"member_{i}" / "model.safetensors").read_bytes()
        for i in range(len(load_ensemble(ensemble_dir).members))
    ]


def test_parallel_member_jobs_write_the_bytes_of_serial_training(tmp_path: Path, data) -> None:
    serial, parallel = _config(parallel_members=False), _config(parallel_members=True)
    workers = Workers(parallel.executor, training_workers=2, parallel_training=True)
    try:
        outs = {}
        for name, cfg, run in (("serial", serial, None), ("parallel", parallel, workers)):
            pre_dir = tmp_path / name / "pre"
            ft_dir = tmp_path / name / "ft"
            runner = None if run is None else run.run_training
            info = pretrain(cfg, data["pre"], pre_dir, "pre", 3, 2, run=runner)
            ft = finetune(cfg, pre_dir, data["pre"], data["new"], ft_dir, "ft", 11, run=runner)
            outs[name] = (pre_dir, ft_dir, info, ft)
            assert not (tmp_path / name / ".pre.staging").exists()
        member_processes = workers._training_executor.worker_pids()
        parents = {_parent_pid(pid) for pid in member_processes.values()}
    finally:
        workers.close()
    (sp, sf, si, sft), (pp, pf, pi, pft) = outs["serial"], outs["parallel"]
    assert _tensors(sp) == _tensors(pp) and _tensors(sf) == _tensors(pf)
    assert (sf / "ensemble.json").read_text() == (pf / "ensemble.json").read_text()
    assert si["final_loss"] == pi["final_loss"] and sft["final_loss"] == pft["final_loss"]
    assert len(member_processes) == 2  # one process per member
    assert len(parents) == 1 and os.getpid() not in parents  # both forked by the fork server

    # ... and both equal today's in-process train_ensemble on the same tables and seeds
    pc = policy_config(serial)
    pre_table, _ = ordered_table(data["pre"]["root"], data["pre"]["keys"], pc, column="demo_id")
    members, _ = train_ensemble(
        pre_table,
        None,
        policy_config=pc,
        train_config=train_config(serial, 30, 3000),
        num_members=2,
    )
    for i, m in enumerate(members):
        saved = load_file(str(pp / f"member_{i}" / "model.safetensors"))
        for key, value in m.state_dict().items():
            assert torch.equal(saved[key], value.detach().cpu()), key


@pytest.mark.parametrize("start_method", ["spawn", fork_server.METHOD])
def test_a_member_process_killed_mid_job_is_retried_once(
    tmp_path: Path, data, monkeypatch, start_method: str
) -> None:
    cfg = _config(parallel_members=True)
    reference = tmp_path / "reference"
    pretrain(_config(parallel_members=False), data["pre"], reference, "pre-kill", 0, 2)
    if start_method == fork_server.METHOD:  # running before the hook is set: only the parent has it
        assert fork_server.start(TRAINING_PRELOAD)
    # member 1 dies (os._exit, like a SIGKILL) after training, before publishing, on its first try
    for name, value in faults.kill_env("train-member:pre-kill:1").items():
        monkeypatch.setenv(name, value)
    events: list[tuple[str, str]] = []
    with LocalProcessExecutor(2, max_retries=1, start_method=start_method) as ex:

        def run(jobs, desc):
            return ex.run(jobs, on_event=lambda kind, job_id, _: events.append((kind, job_id)))

        out = tmp_path / "killed"
        info = pretrain(cfg, data["pre"], out, "pre-kill", 0, 2, run=run)
    retries = [e for e in events if e[0] == "retry"]
    assert [e[1] for e in retries] == ["train-pre-kill-member1"]
    assert len(info["final_loss"]) == 2  # one result per member, the retried one counted once
    assert sorted(p.name for p in out.iterdir()) == [
        "ensemble.json",
        "member_0",
        "member_1",
        "training.json",
    ]
    assert _tensors(out) == _tensors(reference)


@pytest.mark.slow
def test_member_jobs_on_ray_write_the_same_bytes(tmp_path: Path, data) -> None:
    # The same job function as Ray tasks (a local Ray instance): one task per member, each
    # with its resource request; the weights equal the serial loop's.
    pytest.importorskip("ray")
    from uqvla_sim.executor.ray_executor import ray_options

    assert ray_options((("num_gpus", 1.0), ("num_cpus", 1.0), ("trainer", 2.0))) == {
        "num_gpus": 1.0,
        "num_cpus": 1.0,
        "resources": {"trainer": 2.0},
    }
    cfg = _config(parallel_members=True).model_copy(
        update={"executor": _config().executor.model_copy(update={"kind": "ray", "workers": 2})}
    )
    reference = tmp_path / "serial"
    pretrain(_config(parallel_members=False), data["pre"], reference, "pre-ray", 4, 2)
    workers = Workers(cfg.executor, training_workers=2)
    try:
        out = tmp_path / "ray"
        info = pretrain(cfg, data["pre"], out, "pre-ray", 4, 2, run=workers.run_training)
    finally:
        workers.close()
    assert len(info["final_loss"]) == 2
    assert _tensors(out) == _tensors(reference)
