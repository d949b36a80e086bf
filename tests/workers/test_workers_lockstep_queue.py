"""The local executor's shared rollout queue: K episodes per worker in lockstep, free slots
refilled from one queue, so a worker whose episodes end early takes the rest.

Real worker processes, real robosuite envs, the real service on loopback (gRPC).
"""

from __future__ import annotations

import os
import signal
from collections import Counter

import numpy as np
import pytest
from test_workers_batched import _same_episode, rollout_job
from workers_support import grpc_url, service

from uqvla_sim.executor import LocalProcessExecutor
from uqvla_sim.jobs import EpisodeBatchJob, EpisodeJob, WorkerContext, run_job
from uqvla_sim.runner import RunnerConfig

_ = service


@pytest.mark.sim
def test_a_worker_whose_episodes_end_early_takes_the_rest_of_the_shared_queue(service) -> None:
    # Two long episodes first, six short ones after. The first worker's batch gets ep0, ep1
    # (both long), the second's ep2, ep3 (short); the second then takes ep4..ep7 slot by slot
    # while the first is still stepping its long ones. A fixed split (every second episode per
    # worker, as before) ran 4 + 4 and left the second worker idle.
    url = grpc_url(service)
    jobs = [rollout_job(i, url, 160 if i < 2 else 4) for i in range(8)]
    with LocalProcessExecutor(2) as executor:
        executor.submit_lockstep(jobs, slots=2)
        finished: list[str] = []
        results = executor.gather(
            lambda kind, job_id, data: finished.append(job_id) if kind == "finished" else None
        )
    assert list(results) == [j.job_id for j in jobs]
    assert all(r.ok and r.attempts == 1 for r in results.values()), [
        r.error for r in results.values()
    ]
    per_worker = Counter(r.worker for r in results.values())
    long_worker = results["ep0"].worker
    assert results["ep1"].worker == long_worker
    assert per_worker[long_worker] == 2 and sorted(per_worker.values()) == [2, 6]
    assert sorted(finished) == sorted(j.job_id for j in jobs)  # one "finished" per episode
    # and the numbers are those of one episode at a time: the same seeds per decision. The
    # engine's batch of 2 rounds differently from a batch of 1 (~1e-7), which contact physics
    # grows over a long episode (measured: 0 for the first 5 decisions, ~5e-5 by the 40th)
    ctx = WorkerContext()
    try:
        short, long = run_job(jobs[5], ctx), run_job(jobs[0], ctx)
        assert short.ok and long.ok, (short.error, long.error)
        _same_episode(results["ep5"].record, short.record)
        many = results["ep0"].record
        assert (many.steps, many.success) == (long.record.steps, long.record.success)
        assert [d.step for d in many.decisions] == [d.step for d in long.record.decisions]
        for a, b in zip(many.decisions, long.record.decisions, strict=True):
            np.testing.assert_allclose(a.actions, b.actions, atol=1e-3)
    finally:
        ctx.close()


@pytest.mark.sim
def test_a_killed_lockstep_worker_keeps_its_finished_episodes_and_retries_the_rest(
    service,
) -> None:
    # One worker, two slots, four episodes: ep0 ends first and is reported; the worker is then
    # SIGKILLed with ep1 mid-episode. ep0 keeps its result (1 attempt), ep1 runs again in a
    # fresh worker (2 attempts), ep2 and ep3 were still in the queue (1 attempt each).
    url = grpc_url(service)
    jobs = [rollout_job(i, url, 4 if i == 0 else 40) for i in range(4)]
    pids: list[int] = []
    events: list[tuple[str, str]] = []

    def on_event(kind: str, job_id: str, data: dict) -> None:
        events.append((kind, job_id))
        if kind == "started":
            pids.append(int(data["pid"]))
        if kind == "finished" and job_id == "ep0" and len(pids) == 1:
            os.kill(pids[0], signal.SIGKILL)

    with LocalProcessExecutor(1) as executor:
        executor.submit_lockstep(jobs, slots=2)
        results = executor.gather(on_event)
    assert list(results) == ["ep0", "ep1", "ep2", "ep3"]
    assert {k: (r.status, r.attempts) for k, r in results.items()} == {
        "ep0": ("ok", 1),
        "ep1": ("ok", 2),
        "ep2": ("ok", 1),
        "ep3": ("ok", 1),
    }
    assert results["ep0"].worker.endswith(f":{pids[0]}")
    assert not results["ep1"].worker.endswith(f":{pids[0]}")
    assert [e for e in events if e[0] == "retry"] == [("retry", "ep1")]
    assert events.count(("finished", "ep0")) == 1


def test_the_shared_queue_takes_rollouts_only() -> None:
    rollout = EpisodeJob("a", "evaluate", "t/x", 0, service="grpc://127.0.0.1:1")
    demo = EpisodeJob("d", "collect", "t/x", 0, dataset_root="/tmp/nowhere")
    executor = LocalProcessExecutor(1)
    try:
        with pytest.raises(ValueError, match="slots"):
            executor.submit_lockstep([rollout], slots=0)
        with pytest.raises(ValueError, match="not a rollout"):
            executor.submit_lockstep([demo], slots=2)
        executor.submit_lockstep([rollout], slots=2)
        with pytest.raises(ValueError, match="already submitted"):
            executor.submit_lockstep([rollout], slots=2)
    finally:
        executor.close()
    with pytest.raises(ValueError, match="refill"):
        EpisodeBatchJob("b", (demo,), refill=True)


def test_a_lockstep_batch_spreads_its_slots_over_tasks_and_reuses_free_instances() -> None:
    # Affinity by task alone gave one worker's 4 slots 4 episodes of one task: 4 instances of
    # that env to build (18 of 60 rollouts of bench/study.py built an env, against 7 with a
    # fixed split). A slot now prefers a task whose cached instance no other slot steps.
    from uqvla_sim.executor.local import _Worker

    jobs = [
        EpisodeJob(f"{t}{i}", "evaluate", f"tabletop/{t}", i, service="grpc://127.0.0.1:1")
        for t in ("a", "b", "c")
        for i in range(4)
    ]
    executor = LocalProcessExecutor(2)
    try:
        executor.submit_lockstep(jobs, slots=4)
        first, second = _Worker("w1", None, None), _Worker("w2", None, None)  # type: ignore[arg-type]
        executor._workers = [first, second]
        batch = executor._lockstep_batch(first, executor._pick(first))
        assert [j.job_id for j in batch.episodes] == ["a0", "b0", "c0", "a1"]
        assert dict(first.recent) == {
            ("tabletop/a", 128, (), True): 2,
            ("tabletop/b", 128, (), True): 1,
            ("tabletop/c", 128, (), True): 1,
        }
        # b0 ended: its slot takes b again (its instance is free), not the head of the queue
        del first.group["b0"]
        assert executor._pick(first, first.fits).job.job_id == "b1"
    finally:
        executor._workers = []
        executor.close()


def test_the_executor_forgets_envs_as_the_workers_cache_evicts_them_by_kind() -> None:
    # The executor's guess at a worker's env cache (``recent``) follows the cache's two
    # budgets: low-dim envs beyond the rendering envs' budget (6) are still cached.
    from uqvla_sim.executor.local import _Worker
    from uqvla_sim.jobs import MAX_CACHED_ENVS, MAX_CACHED_LOWDIM_ENVS

    def job(name: str, render: bool) -> EpisodeJob:
        runner = RunnerConfig(render=render)
        return EpisodeJob(
            name, "evaluate", f"tabletop/{name}", 0, service="grpc://x:1", runner=runner
        )

    lowdim = [job(f"l{i}", False) for i in range(MAX_CACHED_ENVS + 2)]
    rendering = [job(f"r{i}", True) for i in range(MAX_CACHED_ENVS + 1)]
    executor = LocalProcessExecutor(1)
    try:
        worker = _Worker("w1", None, None)  # type: ignore[arg-type]
        executor._workers = [worker]
        for j in lowdim + rendering:
            executor.submit(j)
            executor._take(worker, len(executor._queue) - 1)
        tasks = [key[0].removeprefix("tabletop/") for key in worker.recent]
        assert tasks == [j.job_id for j in lowdim] + [j.job_id for j in rendering[1:]]
        assert len(lowdim) < MAX_CACHED_LOWDIM_ENVS
    finally:
        executor._workers = []
        executor.close()
