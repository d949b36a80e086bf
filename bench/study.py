"""Study-loop throughput: one reduced study run twice in one invocation, serial then new settings.

The study is a real ``run_experiment`` (embedded service, local sim workers, robosuite, LeRobot
datasets), cut down from a config: the first ``--tasks`` target and pretraining tasks, the first
``--arms`` arms, ``--rounds`` rounds, ``--seeds`` seeds. It runs twice into fresh folders:

- serial (the settings before the throughput work): members train one after another in the
  controller process at 2 intra-op threads with torch's per-tensor AdamW loop
  (``training.fused_optimizer: false``); one environment per worker (K = 1); one dataset
  append per demonstration (``executor.demos_per_append: 1``); arms one after another;
- new: one process per member at 1 thread (``training.parallel_members``) with the fused AdamW
  kernel, K = ``--k`` environments per worker in lockstep, demonstrations published in batches
  (``executor.demos_per_append``, default 8), the arms of a seed as concurrent chains
  (``executor.overlap_arms``; round 0's rollouts are one more chain, run while the members
  fine-tune on the arms' first demonstrations), each evaluation's pool scored while its
  rollouts run (``executor.overlap_pool_scores``; serial: after them), and the embedded
  service's torch at 1 intra-op thread (``service.torch_threads``; the serial run keeps
  torch's default, 2 here). In both runs, worker processes freeze their imports for the
  garbage collector (``uqvla_sim.heap``), envs that never render are built without a GL
  context, and pool scores fill the selection cache (neither run scores a pool twice): none
  of these is a setting.

Physics: the serial run steps robosuite with its own ``env.step``, the new run with
``step_control``'s default (one forward per substep, the OSC substep without robosuite's
Python). Both give the same states bit for bit, so it is not a config field; the bench sets
``UQVLA_PHYSICS_STEP`` for the workers each run starts (``--serial-physics osc`` gives both runs
the fast step, as the bench did before the OSC substep existed).

The fused optimizer rounds differently from the per-tensor loop (last-bit differences), so the
two runs' weights differ slightly and their selections may differ; the equality of parallel and
serial training, and of K environments and one, is what the test suite checks, at equal settings.

It prints the medians of every round's stage timings (manifest ``timings``), pretraining, the
wall time and the CPU seconds of each run side by side, with serial/new ratios, how busy the
cores were, the machine's speed before and after each run (``speed_probe``; the VMs drift), and
whether both runs reached the same selections and success rates.

    nice -n 10 .venv/bin/python bench/study.py [--config configs/small.yaml] [--tasks 3]
        [--arms 2] [--rounds 2] [--seeds 1] [--k 4] [--out DIR] [--json out.json]
    # a quick check of the bench itself (minutes, numbers meaningless):
    nice -n 10 .venv/bin/python bench/study.py --pretrain-steps 300 --finetune-steps 100 \\
        --pretrain-demos 2 --rollouts 2
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from study_costs import STAGES, median, stage_costs  # bench/ is on sys.path as a script

PROBE_TASK = "tabletop/lift_can"
DRIFT_WARN = 1.15  # probes this far apart: the machine, not only the settings, changed

ROOT = Path(__file__).resolve().parents[1]


def reduced(args: argparse.Namespace) -> dict:
    """The config as a dict, cut down as asked (validated later by ExperimentConfig)."""
    import yaml

    data = yaml.safe_load(Path(args.config).read_text())
    data["name"] = f"{data['name']}-bench"
    data["target_tasks"] = data["target_tasks"][: args.tasks]
    data["pretrain_tasks"] = data.get("pretrain_tasks", [])[: args.tasks]
    data["arms"] = data["arms"][: args.arms]
    data["rounds"] = args.rounds
    data["seeds"] = list(data.get("seeds", [0]))[: args.seeds]
    data["experiments"] = args.experiments
    training = dict(data.get("training", {}))
    if args.pretrain_steps:
        training["pretrain_steps"] = args.pretrain_steps
    if args.finetune_steps:
        training["finetune_steps"] = args.finetune_steps
    data["training"] = training
    if args.pretrain_demos is not None:
        data["pretrain_demos_per_task"] = args.pretrain_demos
    if args.rollouts:
        data["evaluation"] = dict(data.get("evaluation", {})) | {"rollouts_per_task": args.rollouts}
    return data


def settings(base: dict, new: bool, k: int) -> dict:
    data = json.loads(json.dumps(base))
    training = data.setdefault("training", {})
    executor = data.setdefault("executor", {})
    service = data.setdefault("service", {})
    if new:
        training |= {"parallel_members": True, "threads": 1, "fused_optimizer": True}
        executor |= {
            "envs_per_worker": k,
            "overlap_arms": True,
            "demos_per_append": 8,
            "overlap_pool_scores": True,
            "overlap_pool_renders": True,
        }
        service |= {"torch_threads": 1}
    else:
        training |= {"parallel_members": False, "threads": 2, "fused_optimizer": False}
        executor |= {
            "envs_per_worker": 1,
            "overlap_arms": False,
            "demos_per_append": 1,
            "overlap_pool_scores": False,
            "overlap_pool_renders": False,
        }
        service.pop("torch_threads", None)
    return data


def run_once(data: dict, root: Path, physics: str) -> dict:
    from uqvla.controller.config import ExperimentConfig
    from uqvla.controller.experiment import run_experiment
    from uqvla_sim.envs.robosuite_stepping import PHYSICS_STEP_ENV

    cfg = ExperimentConfig.model_validate(data)
    before = speed_probe()  # outside the timed run, with the default physics step
    os.environ[PHYSICS_STEP_ENV] = physics  # the sim workers this run starts inherit it
    start, cpu0 = time.perf_counter(), _cpu_s()
    try:
        run_experiment(cfg, root)
    finally:
        os.environ.pop(PHYSICS_STEP_ENV, None)
    wall, cpu = time.perf_counter() - start, _cpu_s() - cpu0
    probe = {"before_ms": before, "after_ms": speed_probe()}
    return {"wall_s": wall, "cpu_s": cpu, "probe": probe} | stage_costs(root)


def speed_probe(steps: int = 40, repeats: int = 3) -> float:
    """This machine's speed now: ms per control step replaying the same expert steps of
    PROBE_TASK with the default physics step, median of ``repeats``.

    Why: on the shared VMs the same code ran the study's physics at 15-38 ms per control step on
    the same day (seed 2 vs seed 1 of the `small` study), with almost no steal time counted.
    The bench's two runs run one after the other, so a change of machine speed between them
    reads as a change of settings unless it is measured before and after each run.
    """
    from lockstep_physics import _alone  # imports physics_step, which sets MUJOCO_GL first
    from physics_step import _expert_actions

    from uqvla_sim.envs import make_env

    env = make_env(PROBE_TASK, camera_size=64, render=False)
    try:
        actions = _expert_actions(env, steps)
        return 1e3 * median([_alone(env, actions) for _ in range(repeats)])
    finally:
        env.close()


def _cpu_s() -> float:
    """CPU seconds of this process (controller and embedded service), of its children that
    have exited, and of those still running with their own exited children: run_experiment
    joins its sim workers and training processes before it returns, so the difference around
    one run is that run's whole CPU use. The training processes are children of the fork
    server, which outlives the run (one per interpreter), so their CPU is the server's
    children's."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system + _live_children_cpu_s()


def _live_children_cpu_s() -> float:
    ticks, total = os.sysconf("SC_CLK_TCK"), 0
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):  # exited while we looked
            continue
        if int(fields[1]) == os.getpid():  # utime, stime, cutime, cstime
            total += sum(int(f) for f in fields[11:15])
    return total / ticks


def table(serial: dict, new: dict) -> str:
    rows = [("stage (median per round)", "serial s", "new s", "serial/new")]

    def add(name: str, a: float | None, b: float | None) -> None:
        ratio = f"{a / b:.2f}x" if a and b else "-"
        rows.append((name, f"{a:.1f}" if a is not None else "-", f"{b:.1f}" if b else "-", ratio))

    for s in STAGES:
        add(s.removesuffix("_s"), median(serial["stages"][s]), median(new["stages"][s]))
    add("pretraining (per seed)", median(serial["pretrain_s"]), median(new["pretrain_s"]))
    add("wall time, whole study", serial["wall_s"], new["wall_s"])
    add("CPU seconds, whole study", serial.get("cpu_s"), new.get("cpu_s"))
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def drift_report(serial: dict, new: dict, ratio: float) -> str:
    """The speed probes around both runs, and the wall ratio with the machine's change taken
    out (first order: each run's wall scaled by its mean probe, as if all work slowed alike)."""
    probes = [serial["before_ms"], serial["after_ms"], new["before_ms"], new["after_ms"]]
    lines = [
        f"speed probe ({PROBE_TASK} physics, ms per control step, before/after): "
        f"serial {probes[0]:.1f}/{probes[1]:.1f}, new {probes[2]:.1f}/{probes[3]:.1f}"
    ]
    slow_serial = (probes[0] + probes[1]) / 2
    slow_new = (probes[2] + probes[3]) / 2
    adjusted = ratio * slow_serial / slow_new
    lines.append(f"wall time new/serial at equal machine speed ~ {adjusted:.3f}")
    spread = max(probes) / min(probes)
    if spread > DRIFT_WARN:
        lines.append(
            f"WARNING: the probes differ by {spread:.2f}x: the machine's speed "
            "changed during the bench, so the raw ratio mixes settings and machine"
        )
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--config", default=str(ROOT / "configs" / "small.yaml"))
    p.add_argument("--tasks", type=int, default=3)
    p.add_argument("--arms", type=int, default=2)
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--seeds", type=int, default=1)
    p.add_argument("--k", type=int, default=4, help="new run: environments per worker")
    p.add_argument("--experiments", nargs="+", default=["active", "calibration"])
    p.add_argument("--pretrain-steps", type=int, default=0, help="override (0: the config's)")
    p.add_argument("--finetune-steps", type=int, default=0, help="override (0: the config's)")
    p.add_argument("--pretrain-demos", type=int, default=None, help="per pretraining task")
    p.add_argument("--rollouts", type=int, default=0, help="evaluation rollouts per task")
    p.add_argument("--only", choices=["serial", "new"], help="run one setting only")
    p.add_argument(
        "--serial-physics",
        choices=["robosuite", "one-forward", "osc"],
        default="robosuite",
        help="the serial run's UQVLA_PHYSICS_STEP (the new run always takes osc)",
    )
    p.add_argument("--out", help="folder for both runs (default: a temp folder)")
    p.add_argument("--json", help="also write the figures here")
    args = p.parse_args()

    base = reduced(args)
    out = Path(args.out or tempfile.mkdtemp(prefix="uqvla-study-bench-"))
    print(
        f"reduced study: {len(base['seeds'])} seed x {len(base['arms'])} arms x "
        f"{base['rounds']} rounds on {len(base['target_tasks'])} tasks; folders under {out}"
    )
    results = {}
    for name in ("serial", "new"):
        if args.only and name != args.only:
            continue
        root = out / name
        if root.exists():
            raise SystemExit(f"{root} exists: use a new --out (the bench times fresh runs)")
        print(f"\n== {name} run ==", flush=True)
        physics = "osc" if name == "new" else args.serial_physics
        print(f"physics step: {physics}", flush=True)
        results[name] = run_once(settings(base, name == "new", args.k), root, physics)
        print(f"{name}: {results[name]['wall_s']:.1f} s wall", flush=True)
    if len(results) == 2:
        serial, new = results["serial"], results["new"]
        print("\n" + table(serial, new))
        ratio = new["wall_s"] / serial["wall_s"]
        print(f"\nwall time new/serial = {ratio:.3f} (target <= 0.4)")
        cores = os.cpu_count() or 1
        for name, run in results.items():  # how busy the cores were: idle time left to fill
            cpu, wall = run["cpu_s"], run["wall_s"]
            use = cpu / (wall * cores)
            print(f"{name}: {cpu:.0f} CPU s over {wall:.0f} s wall = {use:.0%} of {cores} cores")
        for name, run in results.items():  # cache misses of the workers' env caches
            parts = [run[k] for k in ("round0_rollouts", "evaluation_rollouts")]
            builds, secs = sum(p["env_builds"] for p in parts), sum(p["env_build_s"] for p in parts)
            rollouts = sum(p["rollouts"] for p in parts)
            print(f"{name}: {builds} of {rollouts} rollouts built their env ({secs:.0f} s)")
        train = (median(serial["stages"]["train_s"]) or 0) / (
            median(new["stages"]["train_s"]) or float("inf")
        )
        print(f"fine-tuning both members (train stage): {train:.2f}x faster (target >= 1.8x)")
        # The stage time of the overlapped run includes waiting for the training processes
        # while the other arm's members train, and sharing the cores with its rollouts; the
        # members' own loops show the parallel gain alone: one after another (sum) vs
        # side by side (the slower one).
        one_by_one = median([sum(r) for r in serial["member_loops_s"] if r])
        side_by_side = median([max(r) for r in new["member_loops_s"] if r])
        if one_by_one and side_by_side:
            print(
                f"members' training loops per round: {one_by_one:.1f} s one after another vs "
                f"{side_by_side:.1f} s side by side = {one_by_one / side_by_side:.2f}x"
            )
        print(drift_report(serial["probe"], new["probe"], ratio))
        same = serial["outcome"] == new["outcome"]
        print(f"same selections, success rates and cache hits in both runs: {same}")
        cached = [o["scores_cached"] for o in new["outcome"].values()]
        print(f"selections served from the ScoreVFD cache: {sum(map(bool, cached))}/{len(cached)}")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
