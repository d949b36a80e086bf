"""The pool is scored once per ensemble version: ScorePool fills the cache SelectQueries reads.

A real embedded service (HTTP + gRPC on loopback, SQLite store) over a tiny low-dim ensemble;
the engine is wrapped to count how many times each candidate observation is scored per version.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from uqvla.controller.config import ExperimentConfig, ServiceConfig
from uqvla.controller.pool import Candidate, save_observation
from uqvla.controller.service_link import ServiceLink
from uqvla.controller.stages import Context, score_pool
from uqvla.ensemble import make_random_ensemble, save_ensemble
from uqvla.policies.default import DefaultPolicyConfig
from uqvla_client.types import Observation

POLICY = DefaultPolicyConfig(
    chunk_len=4, cameras=(), feature_dim=14, context_dim=16, hidden_dim=32, num_blocks=1
)
TASKS = ("t/a", "t/b")
CONFIG = ExperimentConfig(
    name="pool",
    target_tasks=TASKS,
    arms=[{"name": "save-gu", "strategy": "save", "estimator": "gu", "tau": 1.0}],
)


def _ensemble(root: Path, seed: int) -> tuple[Path, str]:
    version = f"v{seed}"
    ens = make_random_ensemble(2, config=POLICY, seed=seed)
    save_ensemble(ens.members, root / version, version=version)
    return root / version, version


@pytest.fixture()
def ctx(tmp_path: Path):
    rng = np.random.default_rng(0)
    cands = [Candidate(f"{t.replace('/', '-')}-{i}", t, i) for t in TASKS for i in range(3)]
    for c in cands:
        obs = Observation(
            state=rng.normal(size=8).astype(np.float32),
            features=rng.normal(size=14).astype(np.float32),
            task_id=c.task_id,
        )
        save_observation(tmp_path / "pool" / f"{c.candidate_id}.npz", obs, "lift the cube")
    link = ServiceLink(ServiceConfig(num_samples=2, num_steps=3), tmp_path / "service.sqlite")
    context = Context(CONFIG, tmp_path, link, workers=None)  # type: ignore[arg-type]
    try:
        yield context, cands
    finally:
        link.close()


def _count_passes(link: ServiceLink) -> Counter:
    """(version, state bytes) -> times the engine scored that observation."""
    engine = link._handle.services.engine
    real = engine.submit
    seen: Counter = Counter()

    async def submit(observations, seeds, options, timeout, **kw):
        result = await real(observations, seeds, options, timeout, **kw)
        for obs in observations:
            seen[(result.version, np.asarray(obs.state).tobytes())] += 1
        return result

    engine.submit = submit
    return seen


def test_each_pool_is_scored_once_per_ensemble_version(ctx, tmp_path: Path) -> None:
    context, cands = ctx
    link = context.link
    for seed in (0, 1):  # two versions, as two rounds would serve them
        ens_dir, version = _ensemble(tmp_path / "ensembles", seed)
        link.serve(ens_dir, version)
        if seed == 0:  # the pool is not registered yet, as at round 0
            passes = _count_passes(link)
        scored = score_pool(context, cands, ["vfd", "gu", "action_l2"], version)
        for estimator in ("vfd", "gu"):
            sel = link.client.select_queries(
                context.pool_id, 2, tau=1.0, seed=5, strategy="save", estimator=estimator
            )
            assert sel["scores_cached"] is True
            for q in sel["queries"]:  # the selection ranks exactly the ScorePool numbers
                assert q["score"] == scored["candidate_scores"][q["candidate_id"]][estimator]
    per_version = Counter(v for v, _ in passes.elements())
    assert dict(per_version) == {"v0": len(cands), "v1": len(cands)}
    assert set(passes.values()) == {1}  # every candidate once per version


def test_a_remote_service_also_scores_each_pool_once_per_version(ctx, tmp_path: Path) -> None:
    # The controller talks to a service it did not start (its own process in production; a
    # second server here): ScorePool fills that service's cache, so the selection after it on
    # the same version scores nothing.
    from uqvla.server.launch import serve_in_thread
    from uqvla.server.settings import ServerSettings

    context, cands = ctx
    ens_dir, version = _ensemble(tmp_path / "ensembles", 0)
    handle = serve_in_thread(
        ServerSettings(
            ensemble_dir=ens_dir,
            http_port=0,
            grpc_port=0,
            db_path=tmp_path / "remote.sqlite",
            num_samples=2,
            num_steps=3,
            log_json=False,
        )
    )
    remote = ServiceLink(
        ServiceConfig(address=f"grpc://{handle.grpc_address}", num_samples=2, num_steps=3),
        tmp_path / "unused.sqlite",
    )
    try:
        remote._handle = handle  # only so _count_passes can reach the remote engine
        passes = _count_passes(remote)
        remote._handle = None
        context.link = remote
        remote.serve(ens_dir, version)
        scored = score_pool(context, cands, ["vfd", "gu"], version)
        sel = remote.client.select_queries(context.pool_id, 2, tau=1.0, seed=5, estimator="gu")
        assert sel["scores_cached"] is True
        for q in sel["queries"]:
            assert q["score"] == scored["candidate_scores"][q["candidate_id"]]["gu"]
        assert set(passes.values()) == {1} and len(passes) == len(cands)
    finally:
        remote.close()
        handle.stop()


def test_score_pool_refuses_a_service_serving_another_version(ctx, tmp_path: Path) -> None:
    context, cands = ctx
    ens_dir, version = _ensemble(tmp_path / "ensembles", 0)
    context.link.serve(ens_dir, version)
    with pytest.raises(RuntimeError, match="expected 'v9'"):
        score_pool(context, cands, ["vfd"], "v9")
