"""Physics per control step: robosuite's own `env.step` vs `step_control` (one forward per
substep), side by side in one run, with the expert's actions replayed so both loops do the same
work. Also says whether both ended in the same state bit for bit.

    MUJOCO_GL=egl .venv/bin/python bench/physics_step.py [--steps 80] [--repeats 3] [--libero]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import numpy as np  # noqa: E402

from uqvla_sim.envs import make_env  # noqa: E402
from uqvla_sim.envs.robosuite_stepping import step_control  # noqa: E402


def _expert_actions(env, steps: int) -> list[np.ndarray]:
    env.reset(0)
    actions = []
    for _ in range(steps):
        a = np.clip(np.asarray(env.expert_action(), dtype=np.float64), -1.0, 1.0)
        env.env.step(a)
        actions.append(a)
    return actions


def _timed(env, actions, fast: bool) -> tuple[float, np.ndarray]:
    env.reset(0)
    raw = env.env
    start = time.perf_counter()
    for a in actions:
        if fast:
            step_control(raw, a)
        else:
            raw.step(a)
    ms = (time.perf_counter() - start) / len(actions) * 1e3
    return ms, np.array(raw.sim.get_state().flatten())


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=80, help="control steps per timed loop")
    p.add_argument("--repeats", type=int, default=3, help="interleaved repeats (medians)")
    p.add_argument("--libero", action="store_true", help="add libero_object/0")
    args = p.parse_args()
    tasks = ["tabletop/lift_can", "tabletop/stack_blue_on_red", "robosuite/PickPlaceCan"]
    if args.libero:
        tasks.append("libero_object/0")
    print(f"{'task':32s} {'env.step ms':>12s} {'step_control ms':>16s} {'ratio':>6s}  same state")
    for task in tasks:
        env = make_env(task, camera_size=64, render=False)
        actions = _expert_actions(env, args.steps)
        slow, fast, same = [], [], True
        for _ in range(args.repeats):
            ms_a, end_a = _timed(env, actions, fast=False)
            ms_b, end_b = _timed(env, actions, fast=True)
            slow.append(ms_a)
            fast.append(ms_b)
            same &= bool(np.array_equal(end_a, end_b))
        env.close()
        a, b = statistics.median(slow), statistics.median(fast)
        print(f"{task:32s} {a:12.1f} {b:16.1f} {a / b:6.2f}  {same}")


if __name__ == "__main__":
    main()
