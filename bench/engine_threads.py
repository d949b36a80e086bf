"""The service's batches at 1 and 2 torch intra-op threads: wall and CPU time per call, side by side.

`score_batch` (the engine's call: actions + VFD) on the tabletop studies' policy
(configs/small.yaml: low-dim, chunk 16, context 64, hidden 256, 3 blocks), an untrained M = 2
ensemble (weights do not change the cost), B = 5, N_s = 10, at the batch sizes a study's
workers send (K lockstep envs per worker). The thread counts alternate in one process, medians
over the repeats; CPU time is this process's (every thread). It also says whether both thread
counts gave the same actions and scores, bit for bit. On a CPU that sim workers and member
processes share, the CPU column is what the service takes from them (`service.torch_threads`).

    .venv/bin/python bench/engine_threads.py [--batch 1 4 16] [--calls 30] [--repeats 5]
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import torch
import yaml
from vfd import make_observations  # bench/ is on sys.path as a script

from uqvla.ensemble import make_random_ensemble
from uqvla.policies.default import DefaultPolicyConfig
from uqvla.scoring import FusedCache, score_batch

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--batch", type=int, nargs="+", default=[1, 4, 16])
    p.add_argument("--calls", type=int, default=30, help="calls per timed loop")
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args()
    policy = yaml.safe_load((ROOT / "configs" / "small.yaml").read_text())["policy"]
    ens = make_random_ensemble(2, DefaultPolicyConfig(**policy))
    cache = FusedCache()
    print(f"{'batch':>5} {'threads':>7} {'wall ms/call':>13} {'CPU ms/call':>12}  same results")
    for n in args.batch:
        obs = make_observations(n, ens.members[0].spec)
        seeds = list(range(n))
        timings: dict[int, list[tuple[float, float]]] = {1: [], 2: []}
        results = {}
        for _ in range(args.repeats):
            for threads in (1, 2):
                torch.set_num_threads(threads)
                results[threads] = score_batch(ens.members, obs, seeds, fused_cache=cache)
                wall, cpu = time.perf_counter(), time.process_time()
                for _ in range(args.calls):
                    score_batch(ens.members, obs, seeds, fused_cache=cache)
                timings[threads].append(
                    (
                        (time.perf_counter() - wall) / args.calls * 1e3,
                        (time.process_time() - cpu) / args.calls * 1e3,
                    )
                )
        a, b = results[1], results[2]
        same = torch.equal(a.actions, b.actions) and all(
            torch.equal(a.scores[k], b.scores[k]) for k in a.scores
        )
        for threads in (1, 2):
            wall = statistics.median(t[0] for t in timings[threads])
            cpu = statistics.median(t[1] for t in timings[threads])
            print(f"{n:>5} {threads:>7} {wall:>13.1f} {cpu:>12.1f}  {same}")


if __name__ == "__main__":
    main()
