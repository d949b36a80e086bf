"""Demonstrations in batches: a worker simulates several, then publishes them with one append.

Real robosuite envs and real LeRobotDataset folders. The batch must give the dataset the same
episodes (frames, demo ids, metadata) as one append per demonstration, in fewer appends, and
keep the per-demo rules: a failing demo fails alone, a retried batch adds no duplicate.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from workers_support import CAMERA_SIZE, first_task_id

from uqvla_sim.dataset import episode_metadata, open_demonstrations
from uqvla_sim.jobs import EpisodeBatchJob, EpisodeJob, WorkerContext, run_job
from uqvla_sim.runner import RunnerConfig

MAX_STEPS = (3, 5, 4, 6, 2, 4)  # too few for the expert to finish: kept with keep_failed


def _jobs(root: Path, steps=MAX_STEPS) -> list[EpisodeJob]:
    return [
        EpisodeJob(
            job_id=f"demo-{i}",
            mode="collect",
            task_id=first_task_id(),
            init_state_id=i,
            camera_size=CAMERA_SIZE,
            dataset_root=str(root),
            runner=RunnerConfig(max_steps=n, render=False),
            expert_seed=11 * i,
            keep_failed=True,
        )
        for i, n in enumerate(steps)
    ]


def _episodes(root: Path) -> dict[str, dict]:
    """demo id -> its metadata row and its actions, read back through LeRobot."""
    ds = open_demonstrations(root)
    actions: dict[int, list] = {}
    for i in range(len(ds)):
        frame = ds[i]
        actions.setdefault(int(frame["episode_index"]), []).append(frame["action"].numpy())
    return {
        row["demo_id"]: {**row, "actions": np.stack(actions[int(row["episode_index"])])}
        for row in episode_metadata(root)
    }


def _appends(root: Path) -> int:
    """Each append writes one new meta/episodes shard."""
    return len(list((root / "meta" / "episodes").glob("*/*.parquet")))


def _same(a: dict[str, dict], b: dict[str, dict]) -> None:
    assert a.keys() == b.keys()
    for key in a:
        for column in ("length", "task_id", "init_state_id", "success", "tasks"):
            assert a[key][column] == b[key][column], (key, column)
        np.testing.assert_array_equal(a[key]["actions"], b[key]["actions"])


@pytest.mark.sim
def test_a_batch_publishes_what_one_append_per_demo_does_in_one_append(tmp_path) -> None:
    ctx = WorkerContext()
    try:
        one = [run_job(j, ctx) for j in _jobs(tmp_path / "one")]
        batch = EpisodeBatchJob("demos", tuple(_jobs(tmp_path / "batch")))
        result = run_job(batch, ctx)
        again = run_job(batch, ctx, attempt=2)  # a retried batch: nothing added twice
    finally:
        ctx.close()
    assert all(r.ok for r in one) and result.ok, result.error
    assert list(result.value) == [j.job_id for j in batch.episodes]
    assert [r.episode_index for r in result.value.values()] == list(range(len(MAX_STEPS)))
    assert [r.record.steps for r in result.value.values()] == list(MAX_STEPS)
    assert again.ok and [r.episode_index for r in again.value.values()] == list(range(6))
    assert _appends(tmp_path / "one") == len(MAX_STEPS) and _appends(tmp_path / "batch") == 1
    assert open_demonstrations(tmp_path / "batch").num_episodes == len(MAX_STEPS)
    _same(_episodes(tmp_path / "batch"), _episodes(tmp_path / "one"))


@pytest.mark.sim
def test_a_failing_demo_fails_alone_and_the_rest_are_published(tmp_path) -> None:
    root = tmp_path / "demos"
    good = _jobs(root, steps=(3, 4))
    bad = EpisodeJob(**{**good[0].__dict__, "job_id": "bad", "init_state_id": 10**6})
    strict = EpisodeJob(**{**good[0].__dict__, "job_id": "strict", "keep_failed": False})
    ctx = WorkerContext()
    try:
        result = run_job(EpisodeBatchJob("demos", (good[0], bad, strict, good[1])), ctx)
    finally:
        ctx.close()
    assert result.ok
    out = result.value
    assert out["bad"].status == "failed" and "init" in out["bad"].error["message"]
    assert out["strict"].status == "failed" and out["strict"].error["code"] == "EXPERT_FAILED"
    assert out["demo-0"].ok and out["demo-1"].ok
    assert [row["demo_id"] for row in episode_metadata(root)] == ["demo-0", "demo-1"]


def test_collect_batches_reject_mixed_jobs(tmp_path) -> None:
    demo, other_root = _jobs(tmp_path / "a")[0], _jobs(tmp_path / "b")[1]
    rollout = EpisodeJob("r", "evaluate", demo.task_id, 0, service="grpc://127.0.0.1:1")
    with pytest.raises(ValueError, match="all rollouts or all demonstrations"):
        EpisodeBatchJob("b", (demo, rollout))
    with pytest.raises(ValueError, match="one dataset"):
        EpisodeBatchJob("b", (demo, other_root))


@pytest.mark.sim
@pytest.mark.slow
def test_controller_workers_batch_demonstrations_and_keep_one_result_each(tmp_path) -> None:
    # One worker process, 3 demos: batches of min(cap, ceil(3 / (2 x 1))) = 2, so 2 appends
    # instead of 3 (the batch's equality to one append per demo is the first test's).
    from uqvla.controller.config import ExecutorConfig
    from uqvla.controller.workers import Workers

    root = tmp_path / "demos"
    jobs = _jobs(root, (3, 4, 2))
    workers = Workers(ExecutorConfig(workers=1, camera_size=CAMERA_SIZE))
    try:
        assert workers.demo_batch_size(jobs) == 2
        results = workers.run(jobs, "demos")
    finally:
        workers.close()
    assert list(results) == [j.job_id for j in jobs]
    assert all(r.ok for r in results.values())
    assert sorted(r.episode_index for r in results.values()) == list(range(3))
    assert _appends(root) == 2
    assert {row["demo_id"] for row in episode_metadata(root)} == {j.job_id for j in jobs}
    # one append per demo when the cap says so, or when the jobs are not one dataset's demos
    capped = Workers(ExecutorConfig(workers=2, demos_per_append=1))
    assert capped.demo_batch_size(_jobs(root, (3,) * 9)) == 1
    assert workers.demo_batch_size([*jobs[:2], *_jobs(tmp_path / "other", (3, 3))]) == 1
    two = Workers(ExecutorConfig(workers=2))
    assert two.demo_batch_size(_jobs(root, (3,) * 9)) == 3  # ceil(9 / (2 x 2))
    # a multiple of the workers, batches within the cap: 40 -> 6 batches of 7 (not 8+8+8 / 8+8)
    assert two.demo_batch_size(_jobs(root, (3,) * 40)) == 7
    assert two.demo_batch_size(_jobs(root, (3,) * 39)) == 7  # main's D_pre: 7+7+7 / 7+7+4
    assert two.demo_batch_size(_jobs(root, (3,) * 64)) == 8  # 8 batches of the cap
