"""The local executor sends episodes to the worker that has their env cached.

Real worker processes and each worker's real env cache (``WorkerContext``, 6 envs); only the
env itself is a stand-in, so the test counts cache misses without compiling robosuite scenes.
"""

from __future__ import annotations

import os
import time

from uqvla.controller.pool import RenderJob
from uqvla_sim.executor import LocalProcessExecutor
from uqvla_sim.jobs import EpisodeJob, JobResult

TASKS = [f"tabletop/task_{i}" for i in range(10)]  # more tasks than one worker caches (6)
PER_TASK = 4


class _StandInEnv:
    def close(self) -> None:
        pass


def _make_stand_in(task_id: str, **_) -> _StandInEnv:
    time.sleep(0.01)  # a build takes time, so env_build_s > 0 marks a miss
    return _StandInEnv()


def via_cache(job, ctx, emit, attempt):  # an episode or a pool render; top level: picklable
    emit("started", job.job_id, {"pid": os.getpid(), "attempt": attempt})
    ctx._make_env = _make_stand_in
    ctx.env(job)
    time.sleep(0.03)  # the episode or render
    return JobResult(job.job_id, "ok", value={"built": ctx.last_build_s > 0, "pid": os.getpid()})


def _evaluation(tag: str) -> list[EpisodeJob]:
    # task-major, as the controller orders an evaluation's rollouts
    return [
        EpisodeJob(f"{tag}-{task}-{i}", "evaluate", task, i, service="grpc://unused:1")
        for task in TASKS
        for i in range(PER_TASK)
    ]


def test_workers_split_the_tasks_and_later_evaluations_build_no_env() -> None:
    with LocalProcessExecutor(2, job_fn=via_cache) as ex:
        # both workers up first (one warm-up job each), or on a loaded machine the first
        # worker alone could run the whole first evaluation while the second still imports
        warm = [
            EpisodeJob(f"warm-{i}", "evaluate", "tabletop/warm", i, "grpc://unused:1")
            for i in (0, 1)
        ]
        assert len({r.value["pid"] for r in ex.run(warm).values()}) == 2
        first = {k: r for k, r in ex.run(_evaluation("r0")).items() if k.startswith("r0-")}
        second = {k: r for k, r in ex.run(_evaluation("r1")).items() if k.startswith("r1-")}
    assert all(r.ok for r in [*first.values(), *second.values()])
    built = [sum(r.value["built"] for r in rs.values()) for rs in (first, second)]
    # Handing jobs to whichever worker is free alternates the workers along the task-major
    # queue: each sees all 10 tasks, an LRU of 6 misses on every task's first episode, 20
    # builds per evaluation. Split, each worker builds its ~5 tasks once.
    assert built[0] <= 13, built
    assert built[1] <= 3, built
    workers_per_task = {
        task: {r.value["pid"] for job_id, r in second.items() if f"-{task}-" in job_id}
        for task in TASKS
    }
    assert sum(len(p) == 1 for p in workers_per_task.values()) >= 8, workers_per_task


def test_pool_renders_go_to_the_worker_with_the_tasks_rendering_env(tmp_path) -> None:
    """The controller's pool renders (``RenderJob``, not an episode) get the same affinity:
    handed to whichever worker was free, both workers built a rendering env of every task."""
    tasks = TASKS[:3]
    renders = [
        RenderJob(f"render-{task}-{i}", f"{task}-{i}", task, i, str(tmp_path), camera_size=64)
        for task in tasks  # task-major, as the controller orders the pool
        for i in range(8)
    ]
    with LocalProcessExecutor(2, job_fn=via_cache) as ex:
        warm = [
            EpisodeJob(f"warm-{i}", "evaluate", "tabletop/warm", i, "grpc://unused:1")
            for i in (0, 1)
        ]
        assert len({r.value["pid"] for r in ex.run(warm).values()}) == 2
        results = {k: r for k, r in ex.run(renders).items() if k.startswith("render-")}
    assert len(results) == len(renders) and all(r.ok for r in results.values())
    built = sum(r.value["built"] for r in results.values())
    # Split by task, each task's rendering env is built once, and a worker that runs out of
    # its own tasks may build one more of the other's: <= 4. Alternating workers: 6.
    assert built <= 4, built
