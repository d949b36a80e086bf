"""report.md and findings.md sections of the three ablations (ensemble size, paraphrases, τ
sweep), from report.json alone. The findings follow ``findings``' rule: an ordering only where
the paired interval excludes 0 and rests on enough seeds and values, else "not resolved at
this size" with the interval."""

from __future__ import annotations

from uqvla.controller.findings import _compare, claim
from uqvla.controller.report_tables import _pair, fmt_ci, fmt_interval

QUANTITY_NAMES = {
    "success": "success",
    "vfd": "pool VFD (U)",
    "rollout_vfd": "rollout VFD",
}


def _variant_name(k: str | int) -> str:
    return "canonical" if int(k) == 0 else f"P{k}"


# ---- report.md ---------------------------------------------------------------------------


def _ensemble_size_md(es: dict) -> list[str]:
    ref = es["reference"]
    lines = [
        "## Ablation: ensemble size",
        "",
        f"VFD of the first M of {es['trained_members']} trained members on the same pool "
        f"candidates (runs: {', '.join(es['runs'])}); the calibration of Table 1 per M: "
        "−Spearman / −Pearson across tasks, averaged over rounds, mean ± sample std over runs "
        f"[95 % interval; seeds, then rounds]. Column “{ref} − M”: M = {ref}'s −Spearman minus "
        "M's, paired by seed and round.",
        "",
        f"| M | −Spearman | −Pearson | {ref} − M (−Spearman) | saturated |",
        "|---|---|---|---|---|",
    ]
    for m, e in es["by_size"].items():
        d = es["vs_smallest"].get(m, {}).get("neg_spearman")
        lines.append(
            f"| {m} | {_pair(e['neg_spearman'])} {fmt_ci(e.get('neg_spearman_ci'))} | "
            f"{_pair(e['neg_pearson'])} {fmt_ci(e.get('neg_pearson_ci'))} | "
            f"{fmt_interval(d) if d else '—'} | {'yes' if e.get('saturated') else 'no'} |"
        )
    return lines + ["", "![ensemble size](plots/ensemble_size.png)", ""]


def _paraphrase_md(pp: dict) -> list[str]:
    lines = [
        "## Ablation: instruction paraphrases",
        "",
        f"The final policy of {', '.join(pp['runs'])} under each instruction variant (the same "
        "evaluation states and rollout seeds). Per variant: mean ± sample std over runs of the "
        "task mean [95 % interval; seeds, then tasks]; P − canonical paired by seed and task.",
        "",
        "| variant | success | pool VFD (U) | rollout VFD | Δ success | Δ pool VFD |",
        "|---|---|---|---|---|---|",
    ]
    for k, e in pp["by_variant"].items():
        cells = [f"{_pair(e[q]['mean_std'], 3)} {fmt_ci(e[q]['ci'], 3)}" for q in QUANTITY_NAMES]
        vs = pp["vs_canonical"].get(k, {})
        deltas = [fmt_interval(vs[q], 3) if q in vs else "—" for q in ("success", "vfd")]
        lines.append(f"| {_variant_name(k)} | " + " | ".join(cells + deltas) + " |")
    lc = pp["language_calibration"]
    lines += [
        "",
        "Language calibration: per (seed, task), −Spearman / −Pearson across the variants of "
        "pool VFD against success (NaN where either is constant over the variants), averaged "
        f"over tasks: −Spearman {fmt_interval(lc['neg_spearman_ci'])}, −Pearson "
        f"{fmt_interval(lc['neg_pearson_ci'])}.",
        "",
        "Instructions (first task): "
        + "; ".join(
            f"{_variant_name(k)} “{next(iter(texts.values()))}”"
            for k, texts in pp["instructions"].items()
        )
        + ".",
        "",
        "![paraphrases](plots/paraphrase.png)",
        "",
    ]
    return lines


def _tau_md(ts: dict) -> list[str]:
    lines = [
        "## Ablation: τ sweep (exploration vs success)",
        "",
        f"Arms {', '.join(ts['arms'])} ({ts['strategy']}, {ts['estimator']}). Task-weight "
        "entropy: bits of each round's Cat(w), mean over rounds (max log2 K = "
        f"{ts['max_entropy']:.2f}); pick entropy and distinct tasks: the tasks queried over all "
        "rounds. Mean ± sample std over seeds [95 % interval].",
        "",
        "| arm | τ | task-weight entropy | pick entropy | distinct tasks | final SR | seeds |",
        "|---|---|---|---|---|---|---|",
    ]
    for arm, e in ts["by_arm"].items():
        cells = [
            f"{_pair(e[q]['mean_std'])} {fmt_ci(e[q]['ci'])}"
            for q in ("weight_entropy", "pick_entropy", "distinct_tasks", "final_success")
        ]
        lines.append(f"| {arm} | {e['tau']} | " + " | ".join(cells) + f" | {len(e['seeds'])} |")
    if ts["vs_previous_tau"]:
        lines += ["", "| B − A (next τ) | task-weight entropy | final SR |", "|---|---|---|"]
        for key, d in ts["vs_previous_tau"].items():
            lines.append(
                f"| {key} | {fmt_interval(d['weight_entropy'], 3)} | "
                f"{fmt_interval(d['final_success'], 3)} |"
            )
    return lines + ["", "![tau sweep](plots/tau_pareto.png)", ""]


def ablation_markdown(report: dict) -> str:
    lines: list[str] = []
    if report.get("ensemble_size") and report["ensemble_size"]["by_size"]:
        lines += _ensemble_size_md(report["ensemble_size"])
    if report.get("paraphrase") and report["paraphrase"]["runs"]:
        lines += _paraphrase_md(report["paraphrase"])
    if report.get("tau_sweep") and report["tau_sweep"]["by_arm"]:
        lines += _tau_md(report["tau_sweep"])
    return "\n".join(lines)


# ---- findings.md -------------------------------------------------------------------------


def _above_zero(what: str, ci: dict | None) -> str:
    """A sign claim (calibrated: −ρ > 0) under the same rule as an ordering."""
    return claim(ci, f"**{what} is positive**", f"**{what} is negative**", what)


def _ensemble_size_findings(es: dict) -> list[str]:
    ref = es["reference"]
    lines = ["## Ablation: ensemble size", ""]
    for m, e in es["by_size"].items():
        sat = " — **saturated**" if e.get("saturated") else ""
        lines.append(f"- M = {m}: VFD −Spearman {fmt_interval(e['neg_spearman_ci'])}{sat}.")
    lines.append("")
    for m, d in es["vs_smallest"].items():
        lines.append(
            _compare(f"M = {ref}", f"M = {m}", d.get("neg_spearman"), "−Spearman", "above", "below")
        )
    return lines + [""]


def _paraphrase_findings(pp: dict) -> list[str]:
    lines = ["## Ablation: instruction paraphrases", ""]
    for k, vs in pp["vs_canonical"].items():
        name = _variant_name(k)
        lines.append(_compare(name, "canonical", vs["success"], "success", "above", "below"))
        lines.append(_compare(name, "canonical", vs["vfd"], "pool VFD", "above", "below"))
    lc = pp["language_calibration"]
    lines += ["", _above_zero("VFD's −Spearman across instruction variants", lc["neg_spearman_ci"])]
    return lines + [""]


def _tau_findings(ts: dict) -> list[str]:
    lines = ["## Ablation: τ sweep", ""]
    for arm, e in ts["by_arm"].items():
        lines.append(
            f"- {arm} (τ = {e['tau']}): task-weight entropy "
            f"{fmt_interval(e['weight_entropy']['ci'])} bits, final SR "
            f"{fmt_interval(e['final_success']['ci'], 3)} over {len(e['seeds'])} seed(s)."
        )
    lines.append("")
    for key, d in ts["vs_previous_tau"].items():
        b, a = key.split(" - ")
        lines.append(_compare(b, a, d["weight_entropy"], "task-weight entropy", "above", "below"))
        lines.append(_compare(b, a, d["final_success"], "final SR", "above", "below"))
    return lines + [""]


def ablation_findings(report: dict) -> str:
    lines: list[str] = []
    if report.get("ensemble_size") and report["ensemble_size"]["by_size"]:
        lines += _ensemble_size_findings(report["ensemble_size"])
    if report.get("paraphrase") and report["paraphrase"]["runs"]:
        lines += _paraphrase_findings(report["paraphrase"])
    if report.get("tau_sweep") and report["tau_sweep"]["by_arm"]:
        lines += _tau_findings(report["tau_sweep"])
    return "\n".join(lines)
