"""Where a study run's time went, read from its folder (finished or still running).

Prints, for one ``uqvla run`` folder:

- the median of every round's stage timings (manifest ``timings``: select, collect, train,
  evaluate) over rounds >= 1, with the number of rounds behind each median;
- pretraining per seed (both members' training job) and the round-0 evaluations;
- the evaluations' rollouts split into physics, service round trips and the rest, from the
  per-rollout ``physics_s`` / ``service_s`` / ``wall_s`` the sim workers record, with the
  control steps simulated, and how many rollouts waited for their env to be built
  (``env_build_s``, outside ``wall_s``; folders from before it was recorded show none);
- the failure files written so far and their rollouts.

With K > 1 lockstep slots a rollout's ``wall_s`` also covers the other slots' turns, so its
"other" share is the wait for them, not work. Wall time is not in the folder (a resumed run's
``status.json`` holds only its last leg): take it from the run's logs.

    .venv/bin/python bench/study_costs.py RUN_DIR [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

from uqvla.controller.atomic import read_json

STAGES = ("select_s", "collect_s", "train_s", "evaluate_s")


def _rollout_split(rollouts: list[dict]) -> dict[str, float]:
    """Seconds summed over rollouts (each worker's own clock), and control steps."""
    keys = ("wall_s", "physics_s", "service_s", "render_s")
    out = {k: float(sum(r.get(k) or 0.0 for r in rollouts)) for k in keys}
    out["rollouts"] = len(rollouts)
    out["env_builds"] = sum((r.get("env_build_s") or 0.0) > 0 for r in rollouts)
    out["env_build_s"] = float(sum(r.get("env_build_s") or 0.0 for r in rollouts))
    out["steps"] = int(sum(r.get("steps") or 0 for r in rollouts))
    return out


def stage_costs(root: str | Path) -> dict:
    """Per-round stage timings, pretraining, and rollout splits of one run folder."""
    root = Path(root)
    stages: dict[str, list[float]] = {s: [] for s in STAGES}
    loops: list[list[float]] = []  # per round: each member's own training-loop seconds
    outcome: dict[str, dict] = {}
    eval_rollouts: list[dict] = []
    for manifest in sorted((root / "runs").glob("*/round_*/manifest.json")):
        m = read_json(manifest)
        if m["round"] == 0:
            continue
        for s in STAGES:
            if s in m.get("timings", {}):
                stages[s].append(float(m["timings"][s]))
        loops.append([float(x) for x in m["training"].get("member_train_s", [])])
        eval_rollouts += m.get("evaluation", {}).get("rollouts", [])
        outcome[f"{m['run']}/{m['round']}"] = {
            "picks": [q["candidate_id"] for q in m["selection"]["queries"]],
            "success": m["per_task_success"],
            "scores_cached": m["selection"].get("scores_cached"),
        }
    pretrain, round0 = [], []
    for p in sorted((root / "pretrain").glob("pre-*.json")):
        state = read_json(p)
        pretrain.append(float(state["training"]["seconds"]))
        if "round0" in state:
            round0.append(state["round0"]["evaluation"])
    failure_files = sorted((root / "failure").glob("*.json")) if (root / "failure").is_dir() else []
    failure_rollouts = 0
    for f in failure_files:
        data = read_json(f)
        failure_rollouts += len(data.get("failure_calibration", [])) + len(
            data.get("failure_test", [])
        )
    return {
        "stages": stages,
        "member_loops_s": loops,
        "pretrain_s": pretrain,
        "round0_evaluate_s": [float(ev["seconds"]) for ev in round0],
        "evaluation_rollouts": _rollout_split(eval_rollouts),
        "round0_rollouts": _rollout_split([r for ev in round0 for r in ev["rollouts"]]),
        "failure_files": [f.stem for f in failure_files],
        "failure_rollouts": failure_rollouts,
        "outcome": outcome,
    }


def median(values: list[float]) -> float | None:
    return statistics.median(values) if values else None


def describe(costs: dict) -> str:
    lines = ["stage (per round, rounds >= 1)   median s   rounds"]
    for s in STAGES:
        vals = costs["stages"][s]
        med = median(vals)
        lines.append(
            f"  {s.removesuffix('_s'):<30} {med if med is None else round(med, 1)!s:>8}   {len(vals)}"
        )
    pre = costs["pretrain_s"]
    lines.append(f"pretraining per seed (s): {', '.join(f'{x:.0f}' for x in pre) or '-'}")
    r0 = costs["round0_evaluate_s"]
    lines.append(f"round-0 evaluation per seed (s): {', '.join(f'{x:.0f}' for x in r0) or '-'}")
    for name in ("round0_rollouts", "evaluation_rollouts"):
        sp = costs[name]
        if not sp["rollouts"]:
            continue
        rest = sp["wall_s"] - sp["physics_s"] - sp["service_s"] - sp["render_s"]
        wall = sp["wall_s"] or 1.0
        lines.append(
            f"{name}: {sp['rollouts']} rollouts, {sp['steps']} control steps, "
            f"{sp['wall_s'] / sp['rollouts']:.2f} s per rollout (worker clock): "
            f"physics {sp['physics_s'] / wall:.0%} "
            f"({1000 * sp['physics_s'] / max(sp['steps'], 1):.1f} ms/step), "
            f"service {sp['service_s'] / wall:.0%}, render {sp['render_s'] / wall:.0%}, "
            f"other {rest / wall:.0%}; env built for {sp['env_builds']} "
            f"({sp['env_build_s']:.0f} s)"
        )
    lines.append(
        f"failure files: {len(costs['failure_files'])} ({', '.join(costs['failure_files'])}), "
        f"{costs['failure_rollouts']} rollouts"
    )
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("run_dir")
    p.add_argument("--json", help="also write the figures here")
    args = p.parse_args()
    costs = stage_costs(args.run_dir)
    print(describe(costs))
    if args.json:
        Path(args.json).write_text(json.dumps(costs, indent=2) + "\n")


if __name__ == "__main__":
    main()
