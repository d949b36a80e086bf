"""Env builds with and without env affinity in the local executor, side by side in one run.

A study's evaluation is one rollout job per (task, init state), task-major. With more tasks than
a worker caches (the ``small`` study: 10 tasks, 6 cached envs per worker), handing each job to
whichever worker is free sends every task to both workers in turn, and each worker's LRU cache
misses on every task's first episode of an evaluation. With affinity (the default) the workers
split the tasks and keep their envs.

Each pass runs ``--per-task`` episodes of every task on 2 real worker processes with the real
robosuite envs and env cache; an episode resets its init state and steps ``--steps`` control
steps of the zero action (physics only, no policy or service: the bench measures the builds,
not the rollouts). It prints, per setting and pass, the episodes that built their env, the build
seconds, and the wall time, then the ratios.

    MUJOCO_GL=egl nice -n 10 .venv/bin/python bench/env_affinity.py [--tasks 10] [--per-task 4]
        [--passes 2] [--steps 20]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from uqvla_sim.env_api import ACTION_DIM  # noqa: E402
from uqvla_sim.executor import LocalProcessExecutor  # noqa: E402
from uqvla_sim.jobs import EpisodeJob, JobResult  # noqa: E402
from uqvla_sim.runner import RunnerConfig  # noqa: E402


def zero_action_episode(job, ctx, emit, attempt):  # top level: picklable for spawn
    emit("started", job.job_id, {"pid": os.getpid(), "attempt": attempt})
    cpu = time.process_time()
    env = ctx.env(job)
    build_s, build_cpu = ctx.last_build_s, time.process_time() - cpu
    env.reset(job.init_state_id)
    action = np.zeros(ACTION_DIM, np.float32)
    for _ in range(job.runner.max_steps):
        env.step(action)
    value = {"build_s": build_s, "build_cpu_s": build_cpu if build_s > 0 else 0.0}
    return JobResult(job.job_id, "ok", value=value)


def _jobs(tasks: list[str], per_task: int, steps: int, tag: str) -> list[EpisodeJob]:
    runner = RunnerConfig(max_steps=steps, render=False)
    return [
        EpisodeJob(
            f"{tag}-{task}-{i}", "evaluate", task, i, service="grpc://unused:1", runner=runner
        )
        for task in tasks
        for i in range(per_task)
    ]


def run(tasks: list[str], args: argparse.Namespace, affinity: bool) -> list[dict]:
    passes = []
    with LocalProcessExecutor(2, job_fn=zero_action_episode, env_affinity=affinity) as ex:
        # outside the timing: start the two workers (one per call), robosuite imported in each
        ex.run(_jobs(tasks[:1], 1, 1, "warm"))
        ex.run(_jobs(tasks[1:2], 2, 1, "warm2"))
        for p in range(args.passes):
            tag = f"{'aff' if affinity else 'fifo'}{p}"
            start = time.perf_counter()
            results = ex.run(_jobs(tasks, args.per_task, args.steps, tag))
            wall = time.perf_counter() - start
            mine = [r for k, r in results.items() if k.startswith(f"{tag}-")]
            assert all(r.ok for r in mine), [r.error for r in mine if not r.ok][:1]
            passes.append(
                {
                    "builds": sum(r.value["build_s"] > 0 for r in mine),
                    "build_s": sum(r.value["build_s"] for r in mine),
                    "build_cpu_s": sum(r.value["build_cpu_s"] for r in mine),
                    "episodes": len(mine),
                    "wall_s": wall,
                }
            )
    return passes


def main() -> None:
    from uqvla_sim.envs import list_tasks

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--tasks", type=int, default=10)
    p.add_argument("--per-task", type=int, default=4)
    p.add_argument("--passes", type=int, default=2)
    p.add_argument("--steps", type=int, default=20)
    args = p.parse_args()
    tasks = [t.task_id for t in list_tasks("tabletop")][: args.tasks]
    print(f"{len(tasks)} tasks x {args.per_task} episodes per pass, 2 workers, cache of 6 envs")
    rows = {}
    for affinity in (False, True):
        name = "affinity" if affinity else "first come, first served"
        rows[name] = run(tasks, args, affinity)
        for i, r in enumerate(rows[name]):
            print(
                f"{name:<26} pass {i}: {r['builds']:>3}/{r['episodes']} episodes built their env, "
                f"{r['build_s']:6.1f} s building ({r['build_cpu_s']:.1f} CPU s), "
                f"wall {r['wall_s']:6.1f} s",
                flush=True,
            )
    fifo, aff = rows["first come, first served"], rows["affinity"]
    for i, (a, b) in enumerate(zip(fifo, aff, strict=True)):
        print(
            f"pass {i}: builds {a['builds']} -> {b['builds']}, "
            f"wall {a['wall_s']:.1f} -> {b['wall_s']:.1f} s ({b['wall_s'] / a['wall_s']:.2f}x)"
        )


if __name__ == "__main__":
    main()
