"""Member training speed, side by side in one run: the optimizer, the threads, and two members.

The policy is the tabletop studies' (configs/small.yaml and configs/main.yaml: low-dim, chunk 16,
context 64, hidden 256, 3 blocks; batch 64), trained by the real ``train_member`` on an
in-memory frame table of random frames (the speed does not depend on the values). It prints
steps per second for

- torch's per-tensor AdamW loop (its CPU default, what training used before) and the fused
  kernel (``training.fused_optimizer``, now the default), at 1 and 2 intra-op threads;
- two members one after another in one process (the serial setting) against two processes
  side by side at 1 thread each (``training.parallel_members``), in steps of both members per
  second of wall time. Two figures for the processes: their training loops side by side (both
  processes started, warmed up and released together at a barrier, timed from the first loop's
  start to the last one's end), which is what a study's round pays, since its member processes
  live for the whole study; and cold processes, with spawning, imports and the warm-up in the
  wall time. The serial figure times the loops only, as the first does.

    nice -n 10 .venv/bin/python bench/training_step.py [--steps 400]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import time

import numpy as np


def _table(frames: int = 6000):
    from uqvla.training.dataset import FrameTable

    rng = np.random.default_rng(0)
    return FrameTable(
        root="bench",
        state=rng.normal(size=(frames, 8)).astype(np.float32),
        features=rng.normal(size=(frames, 14)).astype(np.float32),
        actions=rng.normal(size=(frames, 7)).astype(np.float32),
        episode_end=np.repeat(np.arange(100, frames + 1, 100), 100),
        task_index=np.zeros(frames, np.int64),
        tasks=["pick up the soda can"],
    )


def _loop_span(
    steps: int, threads: int, fused: bool, seed: int = 0, barrier=None
) -> tuple[float, float]:
    """(start, end) of ``train_member``'s loop for ``steps`` steps on the system-wide monotonic
    clock, after a short warm-up and, with a ``barrier``, once every party is warm."""
    import torch

    from uqvla.policies.default import DefaultPolicyConfig
    from uqvla.training.trainer import TrainConfig, new_member, train_member

    torch.set_num_threads(threads)
    table = _table()
    config = DefaultPolicyConfig(
        chunk_len=16, cameras=(), context_dim=64, hidden_dim=256, num_blocks=3, feature_dim=14
    )
    policy = new_member(config, [table], seed=seed)
    common = dict(batch_size=64, warmup_steps=20, progress=False, num_threads=threads)
    train_member(policy, table, None, TrainConfig(steps=20, fused_optimizer=fused, **common))
    cfg = TrainConfig(steps=steps, seed=seed, fused_optimizer=fused, **common)
    if barrier is not None:
        barrier.wait()
    start = time.perf_counter()  # CLOCK_MONOTONIC: one clock for every process
    train_member(policy, table, None, cfg)
    return start, time.perf_counter()


def _train(steps: int, threads: int, fused: bool, seed: int = 0) -> float:
    """Seconds of the training loop (``_loop_span``)."""
    start, end = _loop_span(steps, threads, fused, seed)
    return end - start


def _worker(args: tuple[int, int, bool, int]) -> float:
    return _train(*args)


def _warm_worker(steps: int, seed: int, barrier, out) -> None:
    out.put(_loop_span(steps, 1, True, seed, barrier))


def _side_by_side(ctx, steps: int) -> float:
    """Wall seconds of two warm member processes' loops run at the same time."""
    barrier, out = ctx.Barrier(2), ctx.Queue()
    procs = [ctx.Process(target=_warm_worker, args=(steps, i, barrier, out)) for i in range(2)]
    for proc in procs:
        proc.start()
    spans = [out.get() for _ in procs]
    for proc in procs:
        proc.join()
    return max(end for _, end in spans) - min(start for start, _ in spans)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=400)
    args = p.parse_args()
    n = args.steps
    rows = []
    for fused in (False, True):
        for threads in (1, 2):
            s = _train(n, threads, fused)
            rows.append(
                (f"one member, {'fused' if fused else 'per-tensor'} AdamW, {threads} thr", n / s)
            )
    base = rows[0][1]
    for name, rate in rows:
        print(f"{name:<42} {rate:6.1f} steps/s   {rate / base:4.2f}x")
    serial = sum(_train(n, 2, False, seed=i) for i in range(2))
    ctx = mp.get_context("spawn")
    warm = _side_by_side(ctx, n)
    start = time.perf_counter()
    with ctx.Pool(2) as pool:
        pool.map(_worker, [(n, 1, True, 0), (n, 1, True, 1)])
    cold = time.perf_counter() - start  # includes the processes' start-up, imports and warm-up
    print(
        f"two members, serial settings (one after another, 2 threads, per-tensor): "
        f"{2 * n / serial:6.1f} steps/s\n"
        f"two members, new settings (2 processes x 1 thread, fused), loops side by side: "
        f"{2 * n / warm:6.1f} steps/s\n"
        f"two members, new settings, cold processes (wall incl. start-up and warm-up): "
        f"{2 * n / cold:6.1f} steps/s\n"
        f"fine-tuning both members: {serial / warm:.2f}x faster (target >= 1.8x); "
        f"{serial / cold:.2f}x with cold processes"
    )


if __name__ == "__main__":
    main()
