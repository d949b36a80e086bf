"""SmolVLA members through the whole controller: a tiny random SmolVLA checkpoint (built offline)
is fine-tuned into two members on D_pre, served by the embedded service, fine-tuned again in one
round, reloaded, and a rerun trains nothing again. Real robosuite, real LeRobotDataset folders,
a real local worker."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from uqvla.controller import run_experiment
from uqvla.controller.atomic import read_json
from uqvla.controller.config import ExperimentConfig
from uqvla_client.conventions import interface_for_suite

TASKS = ["tabletop/lift_red_cube", "tabletop/lift_can"]
HEAD = "model.action_out_proj.weight"  # the action expert's output layer: always trained


def _base_checkpoint(root: Path) -> Path:
    from uqvla.testing.tiny_smolvla import build_smolvla_checkpoint

    ckpt = build_smolvla_checkpoint(
        root, seed=0, cameras=("agentview", "wrist"), image_hw=(32, 32), chunk_size=10
    )
    # the suite's interface, kept with every member trained from it (uqvla_member.json)
    options = {"interface": interface_for_suite("tabletop", 10).to_dict()}
    (ckpt / "uqvla_member.json").write_text(json.dumps(options))
    return ckpt


def _config(checkpoint: Path) -> ExperimentConfig:
    return ExperimentConfig.model_validate(
        {
            "name": "smolvla",
            "experiments": ["active", "calibration"],
            "suite": "tabletop",
            "target_tasks": TASKS,
            # one D_pre demo (every step rendered: the slow part on a loaded machine)
            "pretrain_tasks": ["tabletop/lift_green_cube"],
            "pretrain_demos_per_task": 1,
            "pretrain_target_demos_per_task": 0,
            "pool_size_per_task": 1,
            "arms": [{"name": "random", "strategy": "random", "estimator": "vfd", "tau": 0}],
            "rounds": 1,
            "queries_per_round": 1,
            "members": 2,
            # the VLM prefix's scores: SmolVLA members have one (default members do not)
            "calibration_estimators": ["vfd", "entropy", "perplexity"],
            "policy": {"kind": "smolvla", "checkpoint": str(checkpoint)},
            "training": {
                "pretrain_steps": 2,
                "finetune_steps": 2,
                "batch_size": 2,
                "warmup_steps": 1,
                "parallel_members": False,
            },
            "evaluation": {"rollouts_per_task": 1, "max_steps": 10, "execute_steps": 10},
            "service": {"num_samples": 2, "num_steps": 2},
            "executor": {"kind": "local", "workers": 1, "camera_size": 64},
        }
    )


def _head(member: Path) -> torch.Tensor:
    return load_file(member / "model.safetensors")[HEAD]


@pytest.mark.slow
@pytest.mark.sim
@pytest.mark.timeout(3600)  # measured 123 s at load 3 on 2 cores, > 33 min at load 12
def test_smolvla_members_are_trained_served_and_reloaded(tmp_path: Path) -> None:
    base = _base_checkpoint(tmp_path / "base")
    cfg = _config(base)
    root = tmp_path / "run"
    run_experiment(cfg, root)

    # D_pre holds the cameras SmolVLA reads (rendered at every step of the expert's demo)
    features = read_json(root / "pretrain/d_pre/meta/info.json")["features"]
    assert {"observation.images.agentview", "observation.images.wrist"} <= set(features)
    assert features["observation.images.agentview"]["shape"][:2] == [64, 64]

    pre_dir = root / "pretrain/ensembles/pre-s0-m2"
    r1_dir = root / "runs/random-seed0/ensembles/round_001"
    for ens in (pre_dir, r1_dir):
        entries = read_json(ens / "ensemble.json")["members"]
        assert [e["kind"] for e in entries] == ["lerobot.smolvla"] * 2
        for e in entries:  # relocatable LeRobot checkpoints with the options carried over
            member = ens / e["path"]
            assert read_json(member / "config.json")["vlm_model_name"] == "vlm"
            assert (member / "vlm" / "config.json").is_file()
            assert read_json(member / "uqvla_member.json") == read_json(base / "uqvla_member.json")

    # pretraining: both members start from the checkpoint and move apart (their own seeds)
    start = _head(base)
    pre = [_head(pre_dir / f"member_{i}") for i in range(2)]
    assert not torch.equal(pre[0], start) and not torch.equal(pre[1], start)
    assert not torch.equal(pre[0], pre[1])
    # the round warm-starts each member from its own previous weights and moves it again
    r1 = [_head(r1_dir / f"member_{i}") for i in range(2)]
    for i in range(2):
        assert not torch.equal(r1[i], pre[i])
        assert (r1[i] - pre[i]).abs().max() < (r1[i] - pre[1 - i]).abs().max()

    m1 = read_json(root / "runs/random-seed0/round_001/manifest.json")
    info = read_json(r1_dir / "training.json")
    assert (
        info["new_frames"] > 0
        and info["pre_frames"] == read_json(root / "pretrain/d_pre/meta/info.json")["total_frames"]
    )
    assert m1["training"]["query_ids"] == m1["collection"]["collected"]
    # the service served each version in turn: the rollouts' act answers say which
    m0 = read_json(root / "runs/random-seed0/round_000/manifest.json")
    for manifest, version in ((m0, "pre-s0-m2"), (m1, "random-seed0-r001")):
        served = {r["ensemble_version"] for r in manifest["evaluation"]["rollouts"]}
        assert served == {version} and manifest["ensemble_version"] == version

    # the calibration report has the VLM prefix's rows, scored by the service on the pool; the
    # prefix scores need no noise, so the in-process scores of the same members equal them
    from uqvla.controller.pool import candidate_id, load_observation
    from uqvla.ensemble import load_ensemble
    from uqvla.scoring import score_batch

    report_json = read_json(root / "report.json")
    assert {"vfd", "entropy", "perplexity"} <= set(report_json["calibration"]["estimators"])
    obs = [load_observation(root / "pool" / f"{candidate_id(t, 0)}.npz", t) for t in TASKS]
    for manifest, ens in ((m0, pre_dir), (m1, r1_dir)):
        res = score_batch(
            load_ensemble(ens).members,
            obs,
            [0, 1],
            num_samples=2,
            num_steps=2,
            estimators=("vfd", "entropy", "perplexity"),
        )
        for est in ("entropy", "perplexity"):
            got = [manifest["uncertainty"][est][t] for t in TASKS]
            assert got == pytest.approx(res.scores[est].tolist(), rel=1e-4)
            assert all(v > 0 for v in got)

    # a rerun resumes a finished run: no member is trained or written again
    members = sorted(p for d in (pre_dir, r1_dir) for p in d.glob("member_*/model.safetensors"))
    stamps = [p.stat().st_mtime_ns for p in members]
    report = (root / "report.json").read_text()
    run_experiment(cfg, root)
    assert [p.stat().st_mtime_ns for p in members] == stamps
    assert (root / "report.json").read_text() == report
