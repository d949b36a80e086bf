"""findings.md, generated from report.json: no number in it is typed by hand.

The rule: an ordering (one arm or estimator better than another) is claimed only where the
paired 95 % bootstrap interval of the difference excludes 0, and that interval rests on at
least ``MIN_SEEDS`` seeds and ``MIN_UNITS`` resampled values (a percentile bootstrap over two
tasks can only produce a handful of distinct means, so its "interval" excludes 0 by accident);
anything else reads "not resolved at this size" with the interval and, where it is the reason,
the size. Saturated estimators are named as such and not compared, because their flat numbers
are an artefact, not evidence. The paper's values are constants of the paper
(LIBERO-10, SmolVLA), listed for orientation only: a different suite and policy.
"""

from __future__ import annotations

import math

from uqvla.controller.report_tables import fmt_interval

# The paper's headline numbers (docs/method.md §6), for orientation beside ours.
PAPER_CALIBRATION = {
    "vfd": 0.71,
    "gu": 0.62,
    "action_l2": 0.50,
    "ace": 0.31,
    "decu": 0.31,
    "entropy": 0.10,
    "perplexity": -0.04,
}
PAPER_FAILURE_VFD = {"accuracy": 0.67, "tpr": 0.79, "twa": 0.54, "detection_time": 0.40}


MIN_SEEDS = 2  # seeds are the independent units (own ensemble, acquisition, fine-tuning)
MIN_UNITS = 8  # resampled values behind an interval (seeds x tasks, or seeds)


def _too_small(ci: dict | None) -> str:
    """Why an interval is too small to rank on ("" when it is big enough)."""
    if not ci:
        return ""
    seeds, units = int(ci.get("n_seeds", 0)), int(ci.get("n_units", 0))
    short = [f"{seeds} seed(s) < {MIN_SEEDS}"] if seeds < MIN_SEEDS else []
    short += [f"{units} values < {MIN_UNITS}"] if units < MIN_UNITS else []
    return "too few to rank: " + ", ".join(short) if short else ""


def _resolved(ci: dict | None) -> int:
    """+1 / -1 when the interval lies above / below 0 and is big enough to rank on, else 0."""
    if not ci or ci.get("low") is None or not math.isfinite(ci["low"]) or _too_small(ci):
        return 0
    return 1 if ci["low"] > 0 else -1 if ci["high"] < 0 else 0


def claim(ci: dict | None, positive: str, negative: str, unresolved: str) -> str:
    """The rule's one line: ``positive`` where the interval lies above 0, ``negative`` where it
    lies below, else ``unresolved`` is "not resolved at this size" (and why, if too small)."""
    sign = _resolved(ci)
    if sign:
        return f"- {positive if sign > 0 else negative}: {fmt_interval(ci, 3)}."
    size = _too_small(ci)
    why = f"; {size}" if size else ""
    return f"- {unresolved}: not resolved at this size ({fmt_interval(ci, 3)}{why})."


def _compare(a: str, b: str, ci: dict | None, what: str, better: str, worse: str) -> str:
    return claim(
        ci,
        f"**{a} {better} {b}** in {what}",
        f"**{a} {worse} {b}** in {what}",
        f"{a} vs {b}, {what}",
    )


def _active(report: dict) -> list[str]:
    act = report["active"]
    arms = [a["name"] for a in report["config"]["arms"]]
    lines = ["## Active fine-tuning", ""]
    for arm, fs in act["final_success"].items():
        lines.append(f"- {arm}: final SR {fmt_interval(fs['ci'], 3)} over {fs['seeds']} seed(s).")
    lines.append("")
    for i, b in enumerate(arms):
        for a in arms[:i]:
            d = act["final_success_diff"].get(f"{b} - {a}")
            if d:
                lines.append(_compare(b, a, d, "final SR (B − A)", "above", "below"))
    lines += ["", "Sample efficiency (signed saving on the seed-mean curves):", ""]
    refs = [arms[0]] + [a for a in arms if a == "save-vfd"]
    for key, v in act["sample_efficiency"].items():
        b, a = key.split(" vs ")
        if a not in refs[:1] and b not in refs[1:]:
            continue
        ci = v["ci"]
        note = (
            f"; {v['unreached']} of {len(v['r1'])} levels never reached" if v["unreached"] else ""
        )
        # NaN goes through report.json as null: both mean "undefined"
        if v["saving"] is None or not math.isfinite(v["saving"]):
            lines.append(f"- {b} vs {a}: undefined, {b} never reaches {a}'s final levels.")
            continue
        sign = _resolved(ci)
        size = _too_small(ci)
        note += f"; {size}" if size else ""
        text = (
            f"{b} needs fewer samples than {a}"
            if sign > 0
            else f"{b} needs more samples than {a}"
            if sign < 0
            else f"{b} vs {a}: not resolved at this size"
        )
        lines.append(f"- {text} ({fmt_interval({**ci, 'estimate': v['saving']})}{note}).")
    return lines + [""]


def _calibration(report: dict) -> list[str]:
    cal = report["calibration"]
    lines = ["## Calibration", ""]
    for est, e in cal["estimators"].items():
        ci = dict(e["neg_spearman_ci"])
        sat = (
            " — **saturated**: near-constant scores, the number is an artefact"
            if e.get("saturated")
            else ""
        )
        paper = PAPER_CALIBRATION.get(est)
        p = f" (paper: {paper:.2f})" if paper is not None else ""
        lines.append(f"- {est}: −Spearman {fmt_interval(ci)}{p}{sat}.")
    lines.append("")
    saturated = {e for e, v in cal["estimators"].items() if v.get("saturated")}
    for est, d in cal.get("vs_vfd", {}).items():
        if est in saturated or "vfd" in saturated:
            lines.append(f"- vfd vs {est}, −Spearman: not compared ({est} is saturated).")
            continue
        lines.append(_compare("vfd", est, d.get("neg_spearman"), "−Spearman", "above", "below"))
    return lines + [""]


def _failure(report: dict) -> list[str]:
    fd = report["failure"]
    lines = ["## Failure detection", ""]
    for est, e in fd["estimators"].items():
        m = e["mean"]
        parts = [f"{k} {fmt_interval(m[k]['ci'])}" for k in ("accuracy", "tpr", "twa") if m.get(k)]
        kept = ", ".join(f"{r}: {n}" for r, n in e["kept_tasks_per_run"].items())
        sat = " — **saturated**: it can never exceed its threshold" if e.get("saturated") else ""
        lines.append(f"- {est}: {', '.join(parts) or 'no kept tasks'} (kept tasks {kept}){sat}.")
    vfd = fd["estimators"].get("vfd", {}).get("mean", {})
    paper = [
        f"{k} {v:.2f} (ours {fmt_interval(vfd[k]['ci'])})"
        for k, v in PAPER_FAILURE_VFD.items()
        if vfd.get(k)
    ]
    if paper:
        lines.append(f"- Paper's VFD: {'; '.join(paper)}.")
    lines.append("")
    saturated = {e for e, v in fd["estimators"].items() if v.get("saturated")}
    for est, d in fd.get("vs_vfd", {}).items():
        if est in saturated:
            lines.append(f"- vfd vs {est}: not compared ({est} is saturated).")
            continue
        for k in ("accuracy", "twa"):
            lines.append(_compare("vfd", est, d.get(k), k, "above", "below"))
    return lines + [""]


def _seeds_line(report: dict) -> str:
    """Seeds configured, and how many finished (a study cut short is reported as such)."""
    configured = len(report["config"]["seeds"])
    finals = (report.get("active") or {}).get("final_success") or {}
    done = max((int(v.get("seeds", 0)) for v in finals.values()), default=configured)
    if done == configured:
        return f"{configured} seed(s)"
    return f"{done} of {configured} configured seeds finished (the report uses those)"


def findings_markdown(report: dict) -> str:
    cfg = report["config"]
    lines = [
        f"# Findings: `{cfg['name']}`",
        "",
        "Generated by `uqvla report` from [report.json](report.json); every number is read "
        "from it. An ordering is claimed only where its paired 95 % bootstrap interval excludes "
        f"0 and rests on at least {MIN_SEEDS} seeds and {MIN_UNITS} resampled values; otherwise "
        'it reads "not resolved at this size". Saturated estimators are not compared. '
        "Format: estimate [95 % interval].",
        "",
        f"Size: {len(cfg['target_tasks'])} target tasks, {_seeds_line(report)}, "
        f"R = {cfg['rounds']} rounds of n_e = {cfg['queries_per_round']}, "
        f"{cfg['evaluation']['rollouts_per_task']} evaluation rollouts per task.",
        "",
    ]
    if report.get("active") and report["active"]["final_success"]:
        lines += _active(report)
    if report.get("calibration") and report["calibration"]["estimators"]:
        lines += _calibration(report)
    if report.get("failure") and report["failure"]["estimators"]:
        lines += _failure(report)
    return "\n".join(lines).rstrip() + "\n"
