"""Demonstration collection, side by side in one run: one dataset append per demo vs batches.

Scripted-expert demonstrations of the main job's D_pre tasks (configs/main.yaml, low-dim: no
rendering), collected by the controller's fan-out (``uqvla.controller.workers.Workers``: local
worker processes, real robosuite, a real LeRobotDataset) into a fresh dataset twice: with
``executor.demos_per_append: 1`` (one append per demonstration, the setting before) and with
the default (a worker simulates a batch, then publishes it with one append). Prints the wall
time of each, the appends made (meta/episodes shards), and whether both datasets hold the same
episodes.

    nice -n 10 .venv/bin/python bench/collect.py [--tasks 4] [--per-task 5] [--workers 2]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

ROOT = Path(__file__).resolve().parents[1]


def _jobs(tasks: list[str], per_task: int, root: Path):
    from uqvla.controller.workers import stable_seed
    from uqvla_sim.jobs import EpisodeJob
    from uqvla_sim.runner import RunnerConfig, safe_id

    return [
        EpisodeJob(
            job_id=safe_id(f"pre-{t}-{i}"),
            mode="collect",
            task_id=t,
            init_state_id=i,
            camera_size=64,
            dataset_root=str(root),
            runner=RunnerConfig(render=False),
            expert_seed=stable_seed("pre", t, i),
        )
        for t in tasks
        for i in range(per_task)
    ]


def main() -> None:
    import yaml

    from uqvla.controller.config import ExecutorConfig
    from uqvla.controller.workers import Workers
    from uqvla_sim.dataset import episode_metadata

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--config", default=str(ROOT / "configs" / "main.yaml"))
    p.add_argument("--tasks", type=int, default=4, help="the config's first pretraining tasks")
    p.add_argument("--per-task", type=int, default=5)
    p.add_argument("--workers", type=int, default=2)
    args = p.parse_args()
    tasks = yaml.safe_load(Path(args.config).read_text())["pretrain_tasks"][: args.tasks]
    out = Path(tempfile.mkdtemp(prefix="uqvla-collect-bench-"))
    rows = {}
    for name, cap in (("one append per demo", 1), ("batched appends", None)):
        root = out / ("single" if cap == 1 else "batched")
        config = ExecutorConfig(workers=args.workers, **({"demos_per_append": cap} if cap else {}))
        workers = Workers(config)
        jobs = _jobs(tasks, args.per_task, root)
        try:
            workers.run(jobs[:1], "warm-up")  # start the processes outside the timing
            start = time.perf_counter()
            results = workers.run(jobs[1:], name)
            wall = time.perf_counter() - start
        finally:
            workers.close()
        ok = sum(r.ok for r in results.values())
        appends = len(list((root / "meta" / "episodes").glob("*/*.parquet"))) - 1
        episodes = {(r["demo_id"], r["length"]) for r in episode_metadata(root)}
        rows[name] = (
            wall,
            ok,
            len(jobs) - 1,
            appends,
            episodes,
            workers.demo_batch_size(jobs[1:]),
        )
    print(f"{len(tasks)} tasks x {args.per_task} demos, {args.workers} workers (after 1 warm-up)")
    for name, (wall, ok, n, appends, _, size) in rows.items():
        print(f"{name:<22} {wall:6.1f} s  {ok}/{n} published  {appends} appends  (batch {size})")
    (a, *_), (b, *_) = rows.values()
    same = rows["one append per demo"][4] == rows["batched appends"][4]
    print(f"batched / single wall time = {b / a:.2f} ({a / b:.2f}x faster); same episodes: {same}")


if __name__ == "__main__":
    main()
