"""Parallel members, overlapped arm chains, the pool rendered while Pi_0 trains and pool
scores taken during the evaluation rollouts reach exactly the serial study's results.

Two real runs of a smoke-sized study (embedded service, local workers, robosuite, LeRobot
datasets): the serial settings (the pool rendered after pretraining, each pool scored after its
rollouts), then members as parallel jobs with the arms as concurrent chains, the pool rendered
beside pretraining and each pool scored while its rollouts run. Their manifests must agree on
everything but timings and random ids.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import pytest
import yaml

from uqvla.controller import rounds, run_experiment
from uqvla.controller.atomic import read_json
from uqvla.controller.config import ExperimentConfig
from uqvla.controller.pool import missing_renders, pool_candidates
from uqvla.controller.stages import num_init_states

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
# Wall-clock figures, and ids the service draws at random (uuid4) in every run.
VOLATILE = {
    "timings",
    "seconds",
    "member_train_s",
    "wall_s",
    "render_s",
    "physics_s",
    "service_s",
    "env_build_s",
    "created_at",
    "episode_id",
    "batch_id",
    "query_id",
    "query_ids",
    "collected",
    "missing",
    "reused",
}
# Per-rollout VFD statistics come from act calls that two workers send at the same moment or
# not: the engine's batched matmuls then round differently (~1e-7), in serial runs as well.
# They are compared to a relative tolerance; rounding both to 4 places failed whenever the two
# values straddled a rounding boundary (41.81705 -> 41.817 vs 41.8171 in CI).
ROLLOUT_FLOATS = {"mean_vfd", "max_vfd"}
ROLLOUT_REL_TOL = 1e-5


def _config(tmp: Path, **executor) -> ExperimentConfig:
    data = yaml.safe_load((CONFIGS / "smoke.yaml").read_text())
    data |= {
        "name": "overlap",
        "experiments": ["active"],
        "evaluation": {"rollouts_per_task": 1, "max_steps": 30, "execute_steps": 10},
        "training": data["training"] | {"pretrain_steps": 60, "finetune_steps": 20},
    }
    parallel = executor.pop("parallel_members")
    data["training"] = data["training"] | {"parallel_members": parallel}
    data["executor"] = data["executor"] | executor
    return ExperimentConfig.model_validate(data)


def _normal(value, root: Path, key: str = "", approx: bool = False):
    """Drop volatile fields and local paths; with `approx`, rollout VFD floats become
    pytest.approx so that `a == b` compares them to ROLLOUT_REL_TOL and all else exactly."""
    if isinstance(value, dict):
        return {k: _normal(v, root, k, approx) for k, v in value.items() if k not in VOLATILE}
    if isinstance(value, list):
        return [_normal(v, root, key, approx) for v in value]
    if isinstance(value, str):
        return value.replace(str(root), "<root>")
    if approx and isinstance(value, float) and key in ROLLOUT_FLOATS:
        return pytest.approx(value, rel=ROLLOUT_REL_TOL)
    return value


def _manifests(root: Path, cfg: ExperimentConfig) -> dict:
    return {
        f"{arm.name}/{r}": read_json(root / f"runs/{arm.name}-seed0/round_{r:03d}/manifest.json")
        for arm in cfg.arms
        for r in range(cfg.rounds + 1)
    }


def _pretrain_once_rendered(cfg: ExperimentConfig, pool_dir: Path, seen: list[bool]):
    """`rounds.pretrain`, started only once the whole pool is rendered (or after 120 s): with
    the renders beside the members it starts within seconds; with the renders after
    pretraining, none exists yet, so ``seen`` records False."""
    cands = pool_candidates(list(cfg.target_tasks), cfg.init_ranges(num_init_states(cfg))["pool"])
    real = rounds.pretrain

    def pretrain(*args, **kwargs):
        deadline = time.monotonic() + 120.0
        while missing_renders(cands, pool_dir) and time.monotonic() < deadline:
            time.sleep(0.2)
        seen.append(not missing_renders(cands, pool_dir))
        return real(*args, **kwargs)

    return pretrain


@pytest.mark.slow
@pytest.mark.sim
@pytest.mark.timeout(1800)  # two whole runs; minutes each on a loaded 2-core machine
def test_overlapped_parallel_run_equals_the_serial_run(tmp_path: Path, monkeypatch) -> None:
    serial = _config(
        tmp_path,
        parallel_members=False,
        overlap_arms=False,
        overlap_pool_scores=False,
        overlap_pool_renders=False,
    )
    overlapped = _config(tmp_path, parallel_members=True, overlap_arms=True)
    assert overlapped.executor.overlap_pool_scores  # the default: pool scored during rollouts
    assert overlapped.executor.overlap_pool_renders  # the default: pool rendered beside Pi_0
    runs, rendered_first = {}, []
    for name, cfg in (("serial", serial), ("overlapped", overlapped)):
        root = tmp_path / name
        if name == "overlapped":
            pretrain = _pretrain_once_rendered(cfg, root / "pool", rendered_first)
            monkeypatch.setattr(rounds, "pretrain", pretrain)
        run_experiment(cfg, root)
        runs[name] = (root, _manifests(root, cfg))
    assert rendered_first == [True]  # one Pi_0, whose members waited for the whole pool
    (sr, sm), (orr, om) = runs["serial"], runs["overlapped"]
    assert sm.keys() == om.keys()
    for key in sm:
        a, b = _normal(sm[key], sr), _normal(om[key], orr, approx=True)
        assert a == b, key
        if not key.endswith("/0"):
            assert len(sm[key]["collection"]["collected"]) == len(
                om[key]["collection"]["collected"]
            )
            assert sm[key]["selection"]["scores_cached"] is True  # pool scored once per version
            assert om[key]["selection"]["scores_cached"] is True
            assert all(math.isfinite(x) for x in om[key]["training"]["final_loss"])
    # the members' weights themselves, byte for byte
    for arm in serial.arms:
        for r in range(1, serial.rounds + 1):
            rel = f"runs/{arm.name}-seed0/ensembles/round_{r:03d}"
            for i in range(serial.members):
                f = f"{rel}/member_{i}/model.safetensors"
                assert (sr / f).read_bytes() == (orr / f).read_bytes(), f
