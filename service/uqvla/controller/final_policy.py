"""The final policy the post-study experiments roll out (failure detection, paraphrases), and
the row format of those rollouts.

Both experiments take the configured arm's (else the first arm's) ensemble after the last
round, served under the version name ``<run>-r<R>``; both store each rollout as one row with
per-decision scores, so the reports read them with one reader.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from uqvla.controller.rounds import run_name
from uqvla.names import EPISODE_ESTIMATORS


@dataclass(frozen=True)
class FinalPolicy:
    run: str  # "<arm>-seed<s>"
    ensemble_dir: Path
    version: str  # the name the service serves it under


def final_policy(ctx, arm_name: str | None, seed: int) -> FinalPolicy:
    """The ensemble of arm ``arm_name`` (None: the first arm) after round R of ``seed``."""
    cfg = ctx.config
    arm = cfg.arm(arm_name) if arm_name else cfg.arms[0]
    run = run_name(arm, seed)
    ens_dir = ctx.root / "runs" / run / "ensembles" / f"round_{cfg.rounds:03d}"
    return FinalPolicy(run, ens_dir, f"{run}-r{cfg.rounds:03d}")


def decision_score(d, est: str) -> float:
    """VFD falls back to the decision's own field; an episode estimator (STAC) has no score at
    an episode's first decision: 0, which is what the service's alarm window adds for it too
    (it skips the decision), so the report's alarms are the service's."""
    if est in d.scores:
        return float(d.scores[est])
    if est == "vfd":
        return float(d.vfd)
    return 0.0 if est in EPISODE_ESTIMATORS else float("nan")


def rollout_row(r, estimators) -> dict:
    """One rollout result as stored: task, init state, outcome, length, scores per decision."""
    return {
        "task_id": r.task_id,
        "init_state_id": r.record.init_state_id,
        "success": bool(r.record.success),
        "steps": r.record.steps,
        "scores": {est: [decision_score(d, est) for d in r.record.decisions] for est in estimators},
    }
