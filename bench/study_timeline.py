"""Where a study run's time goes: the controller's stages and every process's CPU over time.

    nice -n 10 .venv/bin/python bench/study_timeline.py [--png out.png] [--json out.json] \\
        -- [bench/study.py's arguments, e.g. --only new --pretrain-steps 300 ...]

Runs ``bench/study.py`` in this process with two recorders:

- the controller's stage functions (pretraining, pool renders and scores, collection,
  fine-tuning, evaluation, reports) wrapped to record when each ran and on which thread
  (the concurrent arm chains are threads: ``chain_0`` is round 0's rollouts, ``chain_1``... the
  arms);
- a sampler thread that reads ``/proc`` every 0.5 s: how busy the machine's cores were, and
  the CPU of each process of the run by role (the controller with the embedded service, the
  sim workers, the member-training processes).

For each run it prints the stages, the windows where at least a third of a core sat idle with
the stages running then, and the idle core-seconds in all; the PNG puts the stage bars above
the CPU by role. The bench's own figures (``bench/study.py``) come out unchanged; the
recorders cost well under 1 % of a core. Linux only (``/proc``).
"""

from __future__ import annotations

import argparse
import functools
import importlib
import json
import os
import sys
import threading
import time
from pathlib import Path

BENCH = Path(__file__).resolve().parent
SAMPLE_S = 0.5
IDLE_CORES = 1 / 3  # a window counts as idle from this many idle cores on

# (module, function) pairs: the controller's stages; spans shorter than 50 ms are dropped
STAGES = {
    "uqvla.controller.rounds": (
        "pretrain",
        "render_pool",
        "score_pool",
        "_collect",
        "finetune",
        "evaluate_and_score",
    ),
    "uqvla.controller.experiment": ("run_experiment", "write_reports"),
}
LABELS = {"_collect": "collect", "evaluate_and_score": "evaluate"}


class Recorder:
    def __init__(self) -> None:
        self.t0 = time.time()
        self.spans: list[dict] = []
        self.samples: list[dict] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._roles: dict[int, str] = {}
        self._looks: dict[int, int] = {}

    # ---- stage spans ---------------------------------------------------------------------

    def wrap(self, module, name: str, label=None) -> None:
        """Record each call of ``module.name``; ``label(args, kwargs)``: its stage, None = skip."""
        fn = getattr(module, name)

        @functools.wraps(fn)
        def timed(*args, **kwargs):
            start = time.time()
            try:
                return fn(*args, **kwargs)
            finally:
                end = time.time()
                stage = label(args, kwargs) if label else LABELS.get(name, name)
                if stage and (end - start >= 0.05 or name == "run_experiment"):
                    span = {
                        "stage": stage,
                        "thread": threading.current_thread().name,
                        "start": start - self.t0,
                        "end": end - self.t0,
                    }
                    with self._lock:
                        self.spans.append(span)

        setattr(module, name, timed)

    # ---- CPU sampler ---------------------------------------------------------------------

    def start_sampling(self) -> None:
        threading.Thread(target=self._sample_loop, name="timeline-sampler", daemon=True).start()

    def stop(self) -> None:
        self._stop.set()

    def _role(self, pid: int) -> str:
        """Spawned children: sim workers load MuJoCo, member-training processes do not. A
        worker still importing has not yet, so a child is looked at again for its first 20
        samples unless MuJoCo is already there."""
        if pid == os.getpid():
            return "controller"
        if self._roles.get(pid) != "sim workers" and self._looks.get(pid, 0) < 20:
            self._looks[pid] = self._looks.get(pid, 0) + 1
            try:
                if b"resource_tracker" in Path(f"/proc/{pid}/cmdline").read_bytes():
                    self._looks[pid] = 20  # multiprocessing's helper, not a job's process
                    self._roles[pid] = "other"
                    return "other"
                maps = Path(f"/proc/{pid}/maps").read_text()
            except OSError:
                return "other"
            self._roles[pid] = "sim workers" if "mujoco" in maps else "training"
        return self._roles.get(pid, "other")

    def _processes(self) -> dict[int, tuple[int, str]]:
        """Descendants of this process (and itself): pid -> (CPU ticks, role)."""
        parents, ticks = {}, {}
        for entry in os.listdir("/proc"):
            if not entry.isdigit():
                continue
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            fields = stat.rsplit(")", 1)[1].split()
            parents[int(entry)] = int(fields[1])
            ticks[int(entry)] = int(fields[11]) + int(fields[12])
        me, ours = os.getpid(), {}
        for pid in ticks:
            p, hops = pid, 0
            while p not in (me, 0, 1) and hops < 8:  # walk up to this process
                p, hops = parents.get(p, 0), hops + 1
            if p == me:
                ours[pid] = (ticks[pid], self._role(pid))
        return ours

    @staticmethod
    def _machine() -> tuple[int, int]:
        values = list(map(int, Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]))
        return sum(values), values[3] + values[4]  # all ticks, idle + iowait

    def _sample_loop(self) -> None:
        hz = os.sysconf("SC_CLK_TCK")
        cores = os.cpu_count() or 1
        before, (total0, idle0) = self._processes(), self._machine()
        start = time.time() - self.t0
        while not self._stop.wait(SAMPLE_S):
            now, (total1, idle1) = self._processes(), self._machine()
            end = time.time() - self.t0
            busy = cores * (1.0 - (idle1 - idle0) / max(1, total1 - total0))
            roles: dict[str, float] = {}
            for pid, (t, role) in now.items():
                if pid in before:
                    used = (t - before[pid][0]) / hz / max(1e-3, end - start)
                    roles[role] = roles.get(role, 0.0) + used
            self.samples.append({"start": start, "t": end, "busy": busy, "roles": roles})
            before, total0, idle0, start = now, total1, idle1, end


# ---- the report ----------------------------------------------------------------------------


def runs(rec: Recorder) -> list[dict]:
    return sorted(
        (s for s in rec.spans if s["stage"] == "run_experiment"), key=lambda s: s["start"]
    )


def idle_windows(rec: Recorder, run: dict, cores: int) -> tuple[list[dict], float]:
    """Merged windows of >= IDLE_CORES idle cores inside ``run``, and the idle core-s in all."""
    windows, total = [], 0.0
    for s in rec.samples:
        # the part of the sample's interval inside the run
        lo, hi = max(s["start"], run["start"]), min(s["t"], run["end"])
        if hi <= lo:
            continue
        idle = max(0.0, cores - s["busy"])
        total += idle * (hi - lo)
        if idle < IDLE_CORES:
            continue
        if windows and lo - windows[-1]["end"] < 1e-3:  # samples are back to back
            windows[-1]["end"] = hi
            windows[-1]["idle_core_s"] += idle * (hi - lo)
        else:
            windows.append({"start": lo, "end": hi, "idle_core_s": idle * (hi - lo)})
    for w in windows:
        w["stages"] = sorted(
            {
                f"{sp['stage']}@{sp['thread']}"
                for sp in rec.spans
                if sp["stage"] != "run_experiment"
                and sp["start"] < w["end"]
                and sp["end"] > w["start"]
            }
        )
    return windows, total


def report(rec: Recorder, cores: int) -> str:
    lines = []
    for i, run in enumerate(runs(rec)):
        t0 = run["start"]
        wall = run["end"] - t0
        windows, idle = idle_windows(rec, run, cores)
        lines.append(f"\n== run {i + 1}: {wall:.1f} s wall ==")
        lines.append(f"{'start s':>8} {'end s':>8} {'s':>6}  stage (thread)")
        for sp in sorted(rec.spans, key=lambda s: s["start"]):
            if sp is run or not (run["start"] <= sp["start"] <= run["end"]):
                continue
            lines.append(
                f"{sp['start'] - t0:8.1f} {sp['end'] - t0:8.1f} {sp['end'] - sp['start']:6.1f}"
                f"  {sp['stage']} ({sp['thread']})"
            )
        lines.append(f"idle windows (>= {IDLE_CORES:.2f} of {cores} cores idle):")
        for w in windows:
            lines.append(
                f"{w['start'] - t0:8.1f} {w['end'] - t0:8.1f} {w['idle_core_s']:6.1f} core-s idle"
                f"  during {', '.join(w['stages']) or 'no stage'}"
            )
        share = idle / (cores * wall) if wall > 0 else float("nan")
        lines.append(f"idle in all: {idle:.1f} core-s of {cores * wall:.0f} ({share:.1%})")
    return "\n".join(lines)


def plot(rec: Recorder, path: Path, cores: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    all_runs = runs(rec)
    fig, axes = plt.subplots(
        2, len(all_runs), figsize=(8.5 * len(all_runs), 6), squeeze=False, sharex="col",
        gridspec_kw={"height_ratios": [1, 1.2]},
    )  # fmt: skip
    stages = sorted({s["stage"] for s in rec.spans} - {"run_experiment"})
    colours = {s: plt.cm.tab10(i % 10) for i, s in enumerate(stages)}
    roles = ["controller", "sim workers", "training", "other"]
    for col, run in enumerate(all_runs):
        t0 = run["start"]
        top, bottom = axes[0][col], axes[1][col]
        spans = [s for s in rec.spans if s is not run and run["start"] <= s["start"] <= run["end"]]
        threads = sorted({s["thread"] for s in spans})
        for s in spans:
            y = threads.index(s["thread"])
            top.barh(y, s["end"] - s["start"], left=s["start"] - t0, color=colours[s["stage"]])
        top.set_yticks(range(len(threads)), threads)
        top.set_title(f"run {col + 1}: {run['end'] - t0:.0f} s wall")
        handles = [plt.Rectangle((0, 0), 1, 1, color=colours[s]) for s in stages]
        top.legend(handles, stages, fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
        samples = [s for s in rec.samples if s["t"] > run["start"] and s["start"] < run["end"]]
        if not samples:  # a run shorter than one sample: stages only
            continue
        left = [s["start"] - t0 for s in samples]
        width = [s["t"] - s["start"] for s in samples]
        base = [0.0] * len(samples)
        for role, colour in zip(roles, ("C0", "C1", "C2", "C7"), strict=True):
            height = [s["roles"].get(role, 0.0) for s in samples]
            bottom.bar(left, height, width, base, align="edge", color=colour, lw=0, label=role)
            base = [b + h for b, h in zip(base, height, strict=True)]
        edges = [*left, left[-1] + width[-1]]
        busy = [s["busy"] for s in samples]
        bottom.stairs(busy, edges, color="k", lw=0.8, label="machine busy")
        bottom.axhline(cores, color="grey", lw=0.5)
        bottom.set_ylim(0, cores * 1.1)
        bottom.set_ylabel("cores busy")
        bottom.set_xlabel("s since the run started")
        bottom.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--png", help="write the timeline plot here")
    p.add_argument("--json", dest="timeline_json", help="write the spans and samples here")
    p.add_argument(
        "study_args", nargs=argparse.REMAINDER, help="-- then bench/study.py's arguments"
    )
    args = p.parse_args()
    study_args = args.study_args[1:] if args.study_args[:1] == ["--"] else args.study_args
    sys.path.insert(0, str(BENCH))
    import study  # bench/study.py: sets MUJOCO_GL before anything imports MuJoCo

    rec = Recorder()
    for module_name, names in STAGES.items():
        module = importlib.import_module(module_name)
        for name in names:
            rec.wrap(module, name)
    # D_pre's demonstrations are one Workers.run call inside the pretraining stage
    from uqvla.controller.workers import Workers

    def d_pre(args: tuple, kwargs: dict) -> str | None:
        desc = kwargs.get("desc", args[2] if len(args) > 2 else "")
        return "D_pre demos" if desc == "D_pre demos" else None

    rec.wrap(Workers, "run", label=d_pre)
    rec.start_sampling()
    sys.argv = [str(BENCH / "study.py"), *study_args]
    try:
        study.main()
    finally:
        rec.stop()
        cores = os.cpu_count() or 1
        print(report(rec, cores))
        if args.png:
            plot(rec, Path(args.png), cores)
            print(f"timeline plot: {args.png}")
        if args.timeline_json:
            Path(args.timeline_json).write_text(
                json.dumps({"spans": rec.spans, "samples": rec.samples}, indent=1) + "\n"
            )


if __name__ == "__main__":
    main()
