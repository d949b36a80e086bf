"""Physics per control step: one environment stepped alone against K environments stepped in
lockstep (round-robin, as a worker with ``executor.envs_per_worker: K`` steps its slots), in one
process, interleaved, medians over the repeats.

Why: in one study bench, rollouts with K = 4 recorded 34-43 ms of ``physics_s`` per control
step, where ``bench/physics_step.py`` puts the same step at ~18 ms alone. If K live simulators
per process slowed each other's steps (caches), K > 1 would cost physics on a CPU service. This
bench found no such slowdown (0.88x), and a later quiet study bench recorded 17.1 ms per step at
K = 4 against 13-17 ms in its speed probes: the 34-43 ms was the VM's speed, which drifts.

    MUJOCO_GL=egl .venv/bin/python bench/lockstep_physics.py [--task tabletop/lift_can] [--k 4]
        [--steps 80] [--repeats 5]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

# physics_step sets MUJOCO_GL before robosuite is imported; its recorder replays the expert
from physics_step import _expert_actions  # bench/ is on sys.path when run as a script

from uqvla_sim.envs import make_env


def _alone(env, actions: list[np.ndarray]) -> float:
    env.reset(0)
    start = time.perf_counter()
    for action in actions:
        env.step(action)
    return (time.perf_counter() - start) / len(actions)


def _lockstep(envs: list, actions: list[np.ndarray]) -> float:
    for env in envs:
        env.reset(0)
    start = time.perf_counter()
    for action in actions:
        for env in envs:
            env.step(action)
    return (time.perf_counter() - start) / (len(actions) * len(envs))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--task", default="tabletop/lift_can")
    p.add_argument("--k", type=int, default=4)
    p.add_argument("--steps", type=int, default=80)
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args()
    envs = [make_env(args.task, camera_size=64, render=False) for _ in range(args.k)]
    try:
        actions = _expert_actions(envs[0], args.steps)
        alone, lockstep = [], []
        for _ in range(args.repeats):  # interleaved, so a change in load hits both
            alone.append(_alone(envs[0], actions))
            lockstep.append(_lockstep(envs, actions))
    finally:
        for env in envs:
            env.close()
    a, k = statistics.median(alone), statistics.median(lockstep)
    print(f"{args.task}, {args.steps} expert steps, {args.repeats} repeats (ms per control step)")
    print(
        f"one env alone:            {1000 * a:.1f}  ({' '.join(f'{1000 * x:.1f}' for x in alone)})"
    )
    print(
        f"{args.k} envs in lockstep:       {1000 * k:.1f}  ({' '.join(f'{1000 * x:.1f}' for x in lockstep)})"
    )
    print(f"lockstep / alone = {k / a:.2f}x")


if __name__ == "__main__":
    main()
