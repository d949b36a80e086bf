"""The report's PNG plots, drawn from report.json alone.

Readable axes: integer rounds, a y-range fitted to the data (so differences of a few points
show), the number of rollouts behind every point in the caption, and saturated estimators
marked "(saturated)" so a flat line is not read as a finding.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np


def _ylim(ax, values: list[float], pad: float = 0.05, lo: float = 0.0, hi: float = 1.0) -> None:
    finite = [v for v in values if v is not None and math.isfinite(v)]
    if not finite:
        return
    low, high = min(finite), max(finite)
    margin = max(pad, 0.1 * (high - low))
    ax.set_ylim(max(lo - 0.01, low - margin), min(hi + 0.01, high + margin))


def readable_x_ticks(ax, values: list[float]) -> None:
    """At most 4 x ticks, with as many decimals as their spacing needs and no more.

    A saturated estimator's scores differ in the 5th or 6th significant digit (DECU: 0.693130 to
    0.693146); matplotlib's default then writes 6 long labels into one 3-inch panel, on top of
    each other.
    """
    from matplotlib.ticker import FormatStrFormatter, MaxNLocator

    finite = [v for v in values if v is not None and math.isfinite(v)]
    ax.xaxis.set_major_locator(MaxNLocator(nbins=3))
    if len(finite) < 2 or max(finite) == min(finite):
        return
    ax.set_xlim(*ax.get_xlim())  # fix the view, so the ticks below are the ones drawn
    ticks = [t for t in ax.get_xticks() if ax.get_xlim()[0] <= t <= ax.get_xlim()[1]]
    if len(ticks) < 2:
        return
    step = min(b - a for a, b in zip(ticks, ticks[1:], strict=False))
    decimals = max(0, math.ceil(-math.log10(step) - 1e-9))
    ax.xaxis.set_major_formatter(FormatStrFormatter(f"%.{decimals}f"))


def _label(est: str, entry: dict) -> str:
    return f"{est} (saturated)" if entry.get("saturated") else est


def _learning_curves(plt, report: dict, path: Path) -> None:
    act = report["active"]
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    shown: list[float] = []
    seeds = 0
    for arm, cs in act["curves"].items():
        n = min(len(c) for c in cs)
        arr = np.array([c[:n] for c in cs])
        mean = arr.mean(0)
        std = arr.std(0, ddof=1) if len(arr) > 1 else np.zeros(n)
        x = np.arange(n)
        ax.plot(x, mean, marker="o", label=f"{arm} ({len(arr)} seeds)")
        ax.fill_between(x, mean - std, mean + std, alpha=0.15)
        shown += list(mean - std) + list(mean + std)
        seeds = max(seeds, len(arr))
    ax.set_xticks(np.arange(report["config"]["rounds"] + 1))
    ax.set_xlabel("round (0 = pretrained ensemble)")
    ax.set_ylabel("macro success rate")
    _ylim(ax, shown)
    ax.set_title("Active fine-tuning: seed mean ± sample std (ddof = 1)", fontsize=10)
    ax.legend(fontsize=8)
    per_point = act.get("rollouts_per_point")
    fig.text(
        0.01,
        0.01,
        f"each point: {per_point} evaluation rollouts per seed "
        f"({report['config']['evaluation']['rollouts_per_task']} per task × "
        f"{len(report['config']['target_tasks'])} tasks)",
        fontsize=7,
    )
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _calibration_scatter(plt, report: dict, path: Path) -> None:
    cal = report["calibration"]
    ests = list(cal["points"])
    fig, axes = plt.subplots(1, len(ests), figsize=(3.2 * len(ests), 3.5), squeeze=False)
    for ax, est in zip(axes[0], ests, strict=True):
        pts = cal["points"][est]
        ax.scatter([p["u"] for p in pts], [p["sr"] for p in pts], c=[p["round"] for p in pts], s=18)
        e = cal["estimators"][est]
        ns = e.get("neg_spearman")
        ci = e.get("neg_spearman_ci") or {}
        head = f"-ρ {ns[0]:.2f}" if ns else "-ρ —"
        if ci.get("low") is not None and math.isfinite(ci["low"]):
            head += f" [{ci['low']:.2f}, {ci['high']:.2f}]"
        ax.set_title(f"{_label(est, e)}\n{head}", fontsize=8)
        _ylim(ax, [p["sr"] for p in pts])
        readable_x_ticks(ax, [p["u"] for p in pts])
        ax.set_xlabel("task mean uncertainty U_k", fontsize=8)
        ax.set_ylabel("task success", fontsize=8)
    rollouts = report["config"]["evaluation"]["rollouts_per_task"]
    fig.text(
        0.01,
        0.01,
        f"one point per (task, round, run): success over {rollouts} rollouts; colour = round; "
        f"runs: {', '.join(cal['runs'])}",
        fontsize=7,
    )
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _failure_detection(plt, report: dict, path: Path) -> None:
    fd = report["failure"]
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.6))
    shown: dict[str, list[float]] = {"accuracy": [], "tpr": [], "twa": []}
    for est, data in fd["estimators"].items():
        for ax, key in zip(axes, shown, strict=True):
            qs, vals = [], []
            for q in report["config"]["failure"]["quantiles"]:
                per = [
                    it["summary"]["per_quantile"]
                    .get(q, it["summary"]["per_quantile"].get(str(q), {}))
                    .get(key)
                    for it in data["per_run"]
                    if it["summary"] and it["summary"]["tasks"]
                ]
                per = [v for v in per if v is not None and math.isfinite(v)]
                if per:
                    qs.append(q)
                    vals.append(float(np.mean(per)))
            ax.plot(qs, vals, marker=".", label=_label(est, data))
            shown[key] += vals
    for ax, key in zip(axes, shown, strict=True):
        ax.set_title(key)
        ax.set_xlabel("quantile q")
        _ylim(ax, shown[key])
    axes[0].legend(fontsize=7)
    runs = fd.get("per_run", {})
    n_test = sum(r["test_rollouts"] for r in runs.values())
    n_fail = sum(r["test_failures"] for r in runs.values())
    n_cal = sum(r["calibration_rollouts"] for r in runs.values())
    fig.text(
        0.01,
        0.01,
        f"{len(runs)} runs: {n_test} test rollouts ({n_fail} failures), {n_cal} calibration "
        "rollouts; metrics averaged over kept tasks, then runs",
        fontsize=7,
    )
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    fig.savefig(path, dpi=120)
    plt.close(fig)


def write_plots(root: Path, report: dict) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plots = root / "plots"
    plots.mkdir(exist_ok=True)
    written = []
    if report.get("active") and report["active"]["curves"]:
        _learning_curves(plt, report, plots / "learning_curves.png")
        written.append("plots/learning_curves.png")
    if report.get("calibration") and report["calibration"]["points"]:
        _calibration_scatter(plt, report, plots / "calibration_scatter.png")
        written.append("plots/calibration_scatter.png")
    if report.get("failure") and report["failure"]["estimators"]:
        _failure_detection(plt, report, plots / "failure_detection.png")
        written.append("plots/failure_detection.png")
    from uqvla.controller.report_ablation_plots import write_ablation_plots  # imports this module

    return written + write_ablation_plots(plt, plots, report)
