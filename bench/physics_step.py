"""Physics per control step, the four modes of `step_control` side by side in one run:
robosuite's own `env.step`, one forward per substep (`one-forward`), that plus the OSC
substep without robosuite's Python (`osc-numpy`), and that as one compiled kernel for the
policy steps too (`osc`, the default). The expert's actions are replayed so
every loop does the same work; the modes are interleaved, medians over the repeats. Also says
whether every mode ended in robosuite's state bit for bit.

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
from uqvla_sim.envs.robosuite_stepping import PHYSICS_STEP_ENV, PHYSICS_STEPS, step_control  # noqa: E402


def _expert_actions(env, steps: int) -> list[np.ndarray]:
    env.reset(0)
    actions = []
    for _ in range(steps):
        a = np.clip(np.asarray(env.expert_action(), dtype=np.float64), -1.0, 1.0)
        env.env.step(a)
        actions.append(a)
    return actions


def _timed(env, actions, mode: str) -> tuple[float, np.ndarray]:
    env.reset(0)
    raw = env.env
    os.environ[PHYSICS_STEP_ENV] = mode
    raw._uqvla_fast_step = None  # step_control decides again, for this mode
    start = time.perf_counter()
    for a in actions:
        step_control(raw, a)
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
    head = "".join(f"{m + ' ms':>16s}" for m in PHYSICS_STEPS)
    print(f"{'task':32s}{head} {'robosuite/osc':>14s} {'osc-numpy/osc':>14s}  same state")
    for task in tasks:
        env = make_env(task, camera_size=64, render=False)
        actions = _expert_actions(env, args.steps)
        times = {m: [] for m in PHYSICS_STEPS}
        same = True
        for _ in range(args.repeats):
            ends = {}
            for mode in PHYSICS_STEPS:
                ms, ends[mode] = _timed(env, actions, mode)
                times[mode].append(ms)
            same &= all(np.array_equal(ends["robosuite"], end) for end in ends.values())
        env.close()
        med = {m: statistics.median(v) for m, v in times.items()}
        cols = "".join(f"{med[m]:16.1f}" for m in PHYSICS_STEPS)
        print(
            f"{task:32s}{cols} {med['robosuite'] / med['osc']:14.2f}"
            f" {med['osc-numpy'] / med['osc']:14.2f}  {same}"
        )


if __name__ == "__main__":
    main()
