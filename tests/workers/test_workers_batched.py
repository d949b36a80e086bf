"""Lockstep rollouts: K envs per worker give the numbers of one episode at a time.

A real robosuite env per slot and the real service (gRPC on loopback); episodes of different
lengths, so slots finish at different steps and refill from the job's queue.
"""

from __future__ import annotations

import numpy as np
import pytest
from workers_support import CAMERA_SIZE, first_task_id, grpc_url, service

from uqvla_sim.jobs import EpisodeBatchJob, EpisodeJob, WorkerContext, run_job
from uqvla_sim.runner import RunnerConfig

_ = service
MAX_STEPS = (8, 20, 12, 4, 16)  # episodes end on their own, at different decisions


def rollout_job(i: int, url: str, max_steps: int) -> EpisodeJob:
    """Rollout ``ep{i}`` of the first task from init state i, with seeds of its own."""
    return EpisodeJob(
        job_id=f"ep{i}",
        mode="evaluate",
        task_id=first_task_id(),
        init_state_id=i,
        service=url,
        camera_size=CAMERA_SIZE,
        runner=RunnerConfig(execute_steps=4, max_steps=max_steps, seed=100 * i, estimators=("gu",)),
    )


def _jobs(url: str) -> list[EpisodeJob]:
    return [rollout_job(i, url, n) for i, n in enumerate(MAX_STEPS)]


def _same_episode(a, b) -> None:
    """Discrete outcomes exactly; floats to the engine's batching tolerance.

    The engine's batched matmuls round differently for a batch of 3 than of 1 (about 1e-7
    relative; its own batching test allows 1e-5), so "identical" is: the same steps, success
    and decisions, and every action and score equal to float32 rounding.
    """
    assert (a.steps, a.success, a.init_state_id) == (b.steps, b.success, b.init_state_id)
    assert [d.step for d in a.decisions] == [d.step for d in b.decisions]
    for da, db in zip(a.decisions, b.decisions, strict=True):
        np.testing.assert_allclose(da.actions, db.actions, rtol=1e-5, atol=1e-6)
        assert da.scores.keys() == db.scores.keys() == {"vfd", "gu"}
        for key in da.scores:
            assert da.scores[key] == pytest.approx(db.scores[key], rel=1e-5, abs=1e-6), key


@pytest.mark.sim
def test_k_envs_in_lockstep_equal_one_episode_at_a_time(service) -> None:
    url = grpc_url(service)
    jobs = _jobs(url)
    ctx = WorkerContext()
    try:
        single = {j.job_id: run_job(j, ctx) for j in jobs}
        batched = {}
        for k in (3, 8):  # 8 > 5 episodes: fewer slots used
            result = run_job(EpisodeBatchJob(f"batch-k{k}", tuple(jobs), slots=k), ctx)
            assert result.ok, result.error
            batched[k] = result.value
    finally:
        ctx.close()
    for results in batched.values():
        assert list(results) == [j.job_id for j in jobs]
        for job in jobs:
            one, many = single[job.job_id], results[job.job_id]
            assert one.ok and many.ok, (one.error, many.error)
            _same_episode(many.record, one.record)
            assert many.record.closed_on_service
            assert many.record.episode_id != one.record.episode_id

    # one env per slot in use, kept between batches: the first single episode built one, the
    # K = 3 batch two more (instances 1, 2), the K = 8 batch two more for its 5 busy slots
    def builds(results: dict) -> int:
        return sum(r.record.env_build_s > 0 for r in results.values())

    assert single["ep0"].record.env_build_s > 0 and builds(single) == 1
    assert builds(batched[3]) == 2 and builds(batched[8]) == 2
    # the lockstep act calls really shared engine passes
    sizes = [
        d.timings.get("batch_size", 1) for r in batched[3].values() for d in r.record.decisions
    ]
    assert max(sizes) >= 2 and max(sizes) <= 3
    assert [len(r.record.decisions) for r in batched[3].values()] == [2, 5, 3, 1, 4]


@pytest.mark.sim
def test_a_failing_episode_ends_only_its_own_slot(service) -> None:
    jobs = _jobs(grpc_url(service))[:3]
    bad = EpisodeJob(
        job_id="bad",
        mode="evaluate",
        task_id=first_task_id(),
        init_state_id=10**6,  # no such init state: this episode cannot start
        service=jobs[0].service,
        camera_size=CAMERA_SIZE,
    )
    ctx = WorkerContext()
    try:
        result = run_job(EpisodeBatchJob("batch", (jobs[0], bad, *jobs[1:]), slots=2), ctx)
    finally:
        ctx.close()
    assert result.ok
    assert result.value["bad"].status == "failed" and result.value["bad"].error["message"]
    assert all(result.value[j.job_id].ok for j in jobs)


def test_batch_jobs_reject_bad_input() -> None:
    job = EpisodeJob("a", "evaluate", "t/x", 0, service="grpc://127.0.0.1:1")
    with pytest.raises(ValueError, match="slots"):
        EpisodeBatchJob("b", (job,), slots=0)
    with pytest.raises(ValueError, match="episodes"):
        EpisodeBatchJob("b", ())
    other = EpisodeJob("c", "evaluate", "t/x", 0, service="grpc://127.0.0.1:2")
    with pytest.raises(ValueError, match="same service"):
        EpisodeBatchJob("b", (job, other))
    np.testing.assert_equal(EpisodeBatchJob("b", (job,), slots=4).slots, 4)


@pytest.mark.sim
@pytest.mark.slow
def test_controller_workers_deal_rollouts_to_lockstep_batches(service) -> None:
    # The controller's fan-out: the same rollouts through real worker processes with K = 1
    # and K = 3 (two workers on the shared queue: 3 slots each), one result per episode.
    from uqvla.controller.config import ExecutorConfig
    from uqvla.controller.workers import Workers

    jobs = _jobs(grpc_url(service))
    results = {}
    for k in (1, 3):
        workers = Workers(ExecutorConfig(workers=2, envs_per_worker=k, camera_size=CAMERA_SIZE))
        try:
            results[k] = workers.run(jobs, f"k={k}")
        finally:
            workers.close()
    assert list(results[3]) == [j.job_id for j in jobs]
    for job in jobs:
        assert results[1][job.job_id].ok and results[3][job.job_id].ok
        _same_episode(results[3][job.job_id].record, results[1][job.job_id].record)


class _CountingEnv:
    def __init__(self, task_id: str) -> None:
        self.task_id, self.closed = task_id, False

    def close(self) -> None:
        self.closed = True


def _job(task_id: str) -> EpisodeJob:
    return EpisodeJob(
        job_id=task_id, mode="evaluate", task_id=task_id, init_state_id=0, service="grpc://x:1"
    )


def test_the_env_cache_never_closes_an_env_another_slot_is_stepping() -> None:
    # The first small study died here: slot 0 fetched task a's env at its episode's start and
    # was still stepping it when slot 1 refilled with tasks b, c: a plain LRU evicted (closed)
    # slot 0's env, the least recently *fetched*, and its next step read a closed sim.
    ctx = WorkerContext(make_env=lambda task_id, **_: _CountingEnv(task_id), max_envs=2)
    a = ctx.env(_job("a"))
    key_a = ctx.last_key
    b = ctx.env(_job("b"), keep={key_a})
    c = ctx.env(_job("c"), keep={key_a})
    assert not a.closed and b.closed and not c.closed
    # without a keep set the cache is a plain LRU of max_envs
    d = ctx.env(_job("d"))
    assert a.closed and not c.closed and not d.closed
    # every env pinned: the cache grows past max_envs rather than close one in use
    pinned = {ctx.env_key(_job("c")), ctx.env_key(_job("d"))}
    e = ctx.env(_job("e"), keep=pinned)
    assert not (c.closed or d.closed or e.closed)


def _lowdim_job(task_id: str) -> EpisodeJob:
    """A rollout of a policy without cameras: its env is built without a GL context."""
    return EpisodeJob(
        job_id=task_id,
        mode="evaluate",
        task_id=task_id,
        init_state_id=0,
        service="grpc://x:1",
        runner=RunnerConfig(render=False),
    )


def test_envs_with_and_without_a_gl_context_are_cached_within_budgets_of_their_own() -> None:
    # Rendering envs (~0.5 GB) and low-dim ones (~68 MB) shared one budget of 6, so a worker's
    # K = 4 lockstep slots over 3 tasks kept rebuilding low-dim envs: 13 of the bench's 48
    # rollouts after round 0 built one.
    envs: dict[str, _CountingEnv] = {}

    def make(task_id: str, **_):
        envs[task_id] = _CountingEnv(task_id)
        return envs[task_id]

    ctx = WorkerContext(make_env=make, max_envs=2, max_lowdim_envs=3)
    for task in ("r1", "r2"):
        ctx.env(_job(task))
    for task in ("x", "y", "z"):
        ctx.env(_lowdim_job(task))
    assert not any(e.closed for e in envs.values())  # 5 envs: two budgets, both full
    ctx.env(_job("r3"))  # a third rendering env evicts the oldest rendering env only
    assert [t for t, e in envs.items() if e.closed] == ["r1"]
    ctx.env(_lowdim_job("w"))  # a fourth low-dim env evicts the oldest low-dim env only
    assert [t for t, e in envs.items() if e.closed] == ["r1", "x"]
    assert ctx.env(_lowdim_job("y")) is envs["y"] and ctx.last_build_s == 0.0
    with pytest.raises(ValueError, match="max_lowdim_envs"):
        WorkerContext(max_lowdim_envs=0)


def test_a_task_back_on_another_slot_reuses_a_free_instance_of_its_env() -> None:
    # Instances were keyed by slot number: a task whose next episode landed on another slot
    # built a new env (1.5 CPU s for a tabletop scene) while its own sat idle in the cache.
    built: list[str] = []

    def make(task_id: str, **_):
        built.append(task_id)
        return _CountingEnv(task_id)

    ctx = WorkerContext(make_env=make, max_envs=6)
    first = ctx.env(_job("a"))  # slot 0
    key_first = ctx.last_key
    second = ctx.env(_job("a"), keep={key_first})  # slot 1 while slot 0 steps: a 2nd instance
    key_second = ctx.last_key
    assert second is not first and key_second != key_first and built == ["a", "a"]
    assert ctx.env(_job("a"), keep={key_second}) is first  # slot 2, slot 0's episode ended
    assert ctx.last_build_s == 0.0
    assert ctx.env(_job("a"), keep={key_first}) is second  # and the other way round
    assert built == ["a", "a"]
    ctx.env(_job("b"))
    assert ctx.last_build_s >= 0.0 and built == ["a", "a", "b"]


def test_a_low_dim_policys_jobs_get_envs_built_without_a_renderer() -> None:
    # A LIBERO env's GL context costs ~0.5 GB; a low-dim study never renders, and the first
    # libero_small run lost a worker to the OOM killer with 6 rendering envs cached.
    built: list[bool] = []

    def make(task_id: str, *, render: bool, **_):
        built.append(render)
        return _CountingEnv(task_id)

    ctx = WorkerContext(make_env=make)
    low_dim = EpisodeJob(
        job_id="l",
        mode="evaluate",
        task_id="a",
        init_state_id=0,
        service="grpc://x:1",
        runner=RunnerConfig(render=False),
    )
    ctx.env(low_dim)
    ctx.env(low_dim)  # cached
    ctx.env(_job("a"))  # a camera policy's job on the same task needs its own, rendering env
    assert built == [False, True]
