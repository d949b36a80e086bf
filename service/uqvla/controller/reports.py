"""Reports from a finished (or partial) experiment folder: report.json, report.md, plots/*.png.

Reads only the files the controller wrote (manifests, failure rollouts), so ``uqvla report
RUN_DIR`` regenerates everything without touching the service or the simulator.
"""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path

import numpy as np

from uqvla.controller.atomic import read_json, write_json, write_text
from uqvla.metrics import (
    TaskRollouts,
    calibration,
    failure_detection_summary,
    fewer_samples,
    mean_std,
    rounds_to_threshold_table,
)

SR_THRESHOLDS = (0.2, 0.4, 0.6, 0.8)


def load_runs(root: Path) -> dict[str, list[dict]]:
    """run name -> its completed round manifests (stage "done"), in round order."""
    runs: dict[str, list[dict]] = {}
    for run_dir in sorted((root / "runs").glob("*")):
        ms = [read_json(p) for p in sorted(run_dir.glob("round_*/manifest.json"))]
        ms = [m for m in ms if m and m.get("stage") == "done"]
        if ms:
            runs[run_dir.name] = ms
    return runs


def _fmt(mean: float | None, std: float | None = None, digits: int = 3) -> str:
    if mean is None or (isinstance(mean, float) and not math.isfinite(mean)):
        return "—"
    if std is None or not math.isfinite(std):
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} ± {std:.{digits}f}"


# ---- active ---------------------------------------------------------------------------------


def active_report(config: dict, runs: dict[str, list[dict]]) -> dict:
    curves: dict[str, list[list[float]]] = defaultdict(list)  # arm -> per seed SR rounds 0..R
    for ms in runs.values():
        curves[ms[0]["arm"]["name"]].append([m["macro_success"] for m in ms])
    full = {a: [c for c in cs if len(c) == config["rounds"] + 1] for a, cs in curves.items()}
    full = {a: cs for a, cs in full.items() if cs}
    out: dict = {
        "curves": curves,
        "final_success": {},
        "rounds_to_threshold": {},
        "fewer_samples": {},
    }
    for arm, cs in full.items():
        out["final_success"][arm] = mean_std([c[-1] for c in cs])
    out["rounds_to_threshold"] = rounds_to_threshold_table(
        {a: [c[1:] for c in cs] for a, cs in full.items()}, SR_THRESHOLDS, first_round=1
    )
    last = min(3, config["rounds"])
    for b, cs_b in full.items():  # "B needs x % fewer samples than A"
        for a, cs_a in full.items():
            if a == b:
                continue
            pairs = [
                fewer_samples(ca[1:], cb[1:], first_round=1, last_rounds=last)
                for ca, cb in zip(cs_a, cs_b, strict=False)
            ]
            out["fewer_samples"][f"{b} vs {a}"] = mean_std(pairs) if pairs else None
    return out


# ---- calibration ----------------------------------------------------------------------------


def calibration_report(config: dict, runs: dict[str, list[dict]]) -> dict:
    """-Spearman / -Pearson of U_k vs SR_k across tasks, per round, per estimator (Table 1)."""
    random_runs = {n: ms for n, ms in runs.items() if ms[0]["arm"]["strategy"] == "random"}
    use = random_runs or runs
    tasks = list(config["target_tasks"])
    out: dict = {"runs": sorted(use), "estimators": {}, "points": {}}
    for est in config["calibration_estimators"]:
        per_seed, points = [], []
        for name, ms in use.items():
            rows = [m for m in ms if est in m.get("uncertainty", {})]
            if not rows:
                continue
            u = np.array([[m["uncertainty"][est][t] for t in tasks] for m in rows])
            sr = np.array([[m["per_task_success"][t] for t in tasks] for m in rows])
            c = calibration(u, sr)
            per_seed.append(
                {
                    "run": name,
                    "neg_spearman_per_round": c.neg_spearman_per_round.tolist(),
                    "neg_pearson_per_round": c.neg_pearson_per_round.tolist(),
                    "neg_spearman": c.neg_spearman,
                    "neg_pearson": c.neg_pearson,
                }
            )
            points += [
                {"round": m["round"], "task": t, "u": float(uu), "sr": float(ss), "run": name}
                for m, urow, srow in zip(rows, u, sr, strict=True)
                for t, uu, ss in zip(tasks, urow, srow, strict=True)
            ]
        if not per_seed:
            continue

        def finite(k: str, per_seed=per_seed) -> list[float]:
            return [p[k] for p in per_seed if p[k] is not None and math.isfinite(p[k])]

        out["estimators"][est] = {
            "per_run": per_seed,
            "neg_spearman": mean_std(finite("neg_spearman")) if finite("neg_spearman") else None,
            "neg_pearson": mean_std(finite("neg_pearson")) if finite("neg_pearson") else None,
        }
        out["points"][est] = points
    return out


# ---- failure detection ----------------------------------------------------------------------


def failure_report(root: Path, config: dict) -> dict:
    files = sorted((root / "failure").glob("*.json"))
    out: dict = {"runs": [], "estimators": {}}
    quantiles = config["failure"]["quantiles"]
    window = config["failure"]["window"]
    by_est: dict[str, list[dict]] = defaultdict(list)
    for f in files:
        data = read_json(f)
        out["runs"].append(data["run"])
        for est in config["failure"]["estimators"]:
            tasks: dict[str, TaskRollouts] = {}
            dropped = []
            for task in config["target_tasks"]:
                cal = [
                    np.array(r["scores"][est])
                    for r in data["failure_calibration"]
                    if r["task_id"] == task and r["success"] and r["scores"][est]
                ]
                test = [
                    r for r in data["failure_test"] if r["task_id"] == task and r["scores"][est]
                ]
                if not cal or not test:
                    dropped.append(task)
                    continue
                tasks[task] = TaskRollouts(
                    calibration_scores=cal,
                    test_scores=[np.array(r["scores"][est]) for r in test],
                    test_failed=[not r["success"] for r in test],
                )
            summary = failure_detection_summary(tasks, quantiles, window) if tasks else None
            by_est[est].append(
                {"run": data["run"], "summary": summary, "no_successful_calibration": dropped}
            )
    for est, items in by_est.items():
        means = defaultdict(list)
        for it in items:
            if it["summary"] and it["summary"]["tasks"]:
                for k, v in it["summary"]["mean"].items():
                    means[k].append(v)
        out["estimators"][est] = {
            "per_run": items,
            "mean": {
                k: mean_std([x for x in v if math.isfinite(x)])
                if any(math.isfinite(x) for x in v)
                else None
                for k, v in means.items()
            },
        }
    return out


# ---- plots and markdown ---------------------------------------------------------------------


def _plots(root: Path, report: dict) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plots = root / "plots"
    plots.mkdir(exist_ok=True)
    written = []
    act = report.get("active")
    if act and act["curves"]:
        fig, ax = plt.subplots(figsize=(6, 4))
        for arm, cs in act["curves"].items():
            n = min(len(c) for c in cs)
            arr = np.array([c[:n] for c in cs])
            mean, std = arr.mean(0), arr.std(0)
            x = np.arange(n)
            ax.plot(x, mean, marker="o", label=arm)
            ax.fill_between(x, mean - std, mean + std, alpha=0.2)
        ax.set_xlabel("round")
        ax.set_ylabel("macro success rate")
        ax.set_ylim(-0.05, 1.05)
        ax.set_title("Active fine-tuning: learning curves (mean ± std over seeds)")
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(plots / "learning_curves.png", dpi=120)
        plt.close(fig)
        written.append("plots/learning_curves.png")
    cal = report.get("calibration")
    if cal and cal["points"]:
        ests = list(cal["points"])
        fig, axes = plt.subplots(1, len(ests), figsize=(3.2 * len(ests), 3.2), squeeze=False)
        for ax, est in zip(axes[0], ests, strict=True):
            pts = cal["points"][est]
            ax.scatter(
                [p["u"] for p in pts], [p["sr"] for p in pts], c=[p["round"] for p in pts], s=18
            )
            e = cal["estimators"][est]["neg_spearman"]
            ax.set_title(f"{est}: -ρ {_fmt(*(e or (None, None)), digits=2)}", fontsize=9)
            ax.set_ylim(-0.05, 1.05)
            ax.ticklabel_format(axis="x", useOffset=False)
            ax.set_xlabel("task mean uncertainty U_k")
            ax.set_ylabel("task success")
        fig.tight_layout()
        fig.savefig(plots / "calibration_scatter.png", dpi=120)
        plt.close(fig)
        written.append("plots/calibration_scatter.png")
    fd = report.get("failure")
    if fd and fd["estimators"]:
        fig, axes = plt.subplots(1, 3, figsize=(11, 3.4))
        for est, data in fd["estimators"].items():
            for ax, key in zip(axes, ("accuracy", "tpr", "twa"), strict=True):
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
                ax.plot(qs, vals, marker=".", label=est)
                ax.set_title(key)
                ax.set_xlabel("quantile q")
        axes[0].legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(plots / "failure_detection.png", dpi=120)
        plt.close(fig)
        written.append("plots/failure_detection.png")
    return written


def _markdown(report: dict) -> str:
    cfg = report["config"]
    lines = [
        f"# Experiment `{cfg['name']}`",
        "",
        f"Suite `{cfg['suite']}`, {len(cfg['target_tasks'])} target tasks, R = {cfg['rounds']}, "
        f"n_e = {cfg['queries_per_round']}, M = {cfg['members']}, λ = {cfg['training']['lam']}, "
        f"seeds {cfg['seeds']}, {cfg['evaluation']['rollouts_per_task']} evaluation rollouts per task. "
        "Numbers are as measured; — = undefined (constant vector, or not reached).",
        "",
    ]
    act = report.get("active")
    if act and act["curves"]:
        lines += [
            "## Active fine-tuning",
            "",
            "| arm | SR per round (mean over seeds) | final SR |",
            "|---|---|---|",
        ]
        for arm, cs in act["curves"].items():
            n = min(len(c) for c in cs)
            mean = np.array([c[:n] for c in cs]).mean(0)
            fs = act["final_success"].get(arm)
            lines.append(
                f"| {arm} | {' '.join(f'{v:.2f}' for v in mean)} | {_fmt(*(fs or (None, None)))} |"
            )
        lines += ["", "Rounds to reach a macro SR (mean ± std over the seeds that reach it):", ""]
        lines += ["| arm | " + " | ".join(f"SR ≥ {t}" for t in SR_THRESHOLDS) + " |"]
        lines += ["|---|" + "---|" * len(SR_THRESHOLDS)]
        for arm, row in act["rounds_to_threshold"].items():
            cells = []
            for t in SR_THRESHOLDS:
                c = row.get(t) or row.get(str(t)) or {}
                cells.append(
                    f"{_fmt(c.get('mean'), c.get('std'), 1)} ({c.get('reached', 0)}/{c.get('seeds', 0)})"
                )
            lines.append(f"| {arm} | " + " | ".join(cells) + " |")
        if act["fewer_samples"]:
            lines += [
                "",
                "Sample efficiency (fraction fewer samples, B vs A; METHOD.md §6 averaged over "
                "r1 in {R-2, R-1, R}). Read with the curves: the formula credits savings whenever "
                "B reaches A's round-r1 level earlier, so flat curves (e.g. all zero) give "
                "non-zero 'savings' both ways.",
                "",
                "| B vs A | fewer samples |",
                "|---|---|",
            ]
            for k, v in act["fewer_samples"].items():
                lines.append(f"| {k} | {_fmt(*(v or (None, None)), digits=2)} |")
        lines += ["", "![learning curves](plots/learning_curves.png)", ""]
    cal = report.get("calibration")
    if cal and cal["estimators"]:
        lines += [
            "## Calibration (task uncertainty vs task success)",
            "",
            f"Runs: {', '.join(cal['runs'])}. −Spearman / −Pearson averaged over rounds, then mean ± std over runs.",
            "",
            "| estimator | −Spearman | −Pearson | −Spearman per round (first run) |",
            "|---|---|---|---|",
        ]
        for est, e in cal["estimators"].items():
            per = e["per_run"][0]["neg_spearman_per_round"]
            lines.append(
                f"| {est} | {_fmt(*(e['neg_spearman'] or (None, None)), digits=2)} | "
                f"{_fmt(*(e['neg_pearson'] or (None, None)), digits=2)} | "
                f"{' '.join(_fmt(v, digits=2) for v in per)} |"
            )
        lines += ["", "![calibration](plots/calibration_scatter.png)", ""]
    fd = report.get("failure")
    if fd and fd["estimators"]:
        lines += [
            "## Failure detection (final policy)",
            "",
            f"Runs: {', '.join(fd['runs'])}. Averaged over quantiles {cfg['failure']['quantiles'][0]}…"
            f"{cfg['failure']['quantiles'][-1]} and over the kept tasks (≥ 2 rollouts of each outcome).",
            "",
            "| estimator | accuracy | TPR | TNR | DT | TWA | kept tasks |",
            "|---|---|---|---|---|---|---|",
        ]
        for est, e in fd["estimators"].items():
            mean = e["mean"]
            kept = sorted(
                {t for it in e["per_run"] if it["summary"] for t in it["summary"]["tasks"]}
            )
            cells = [
                _fmt(*(mean.get(k) or (None, None)), digits=2)
                for k in ("accuracy", "tpr", "tnr", "detection_time", "twa")
            ]
            lines.append(f"| {est} | " + " | ".join(cells) + f" | {len(kept)} |")
        lines += ["", "![failure detection](plots/failure_detection.png)", ""]
    return "\n".join(lines) + "\n"


def write_reports(root: str | Path) -> Path:
    """(Re)write report.json, report.md and plots/*.png from the folder's files."""
    root = Path(root)
    config = read_json(root / "config.json")
    if config is None:
        raise FileNotFoundError(f"{root} is not an experiment folder (no config.json)")
    runs = load_runs(root)
    report: dict = {"config": config, "runs": {n: len(ms) - 1 for n, ms in runs.items()}}
    if runs:
        report["active"] = active_report(config, runs)
        if "calibration" in config["experiments"]:
            report["calibration"] = calibration_report(config, runs)
    if "failure" in config["experiments"] and (root / "failure").is_dir():
        report["failure"] = failure_report(root, config)
    report["plots"] = _plots(root, report)
    write_json(root / "report.json", report)
    write_text(root / "report.md", _markdown(report))
    return root / "report.md"


PUBLISHED_FILES = ("report.md", "report.json", "config.json")


def publish_reports(root: str | Path, dest: str | Path) -> Path:
    """Regenerate the reports, then copy them (Markdown, JSON, the config, plots) into ``dest``.

    ``dest`` is what gets committed (e.g. docs/study_small/): the Markdown's relative plot links
    resolve there too, and the manifests and datasets stay in the run folder.
    """
    import shutil

    root, dest = Path(root), Path(dest)
    write_reports(root)
    (dest / "plots").mkdir(parents=True, exist_ok=True)
    for name in PUBLISHED_FILES:
        shutil.copyfile(root / name, dest / name)
    for png in sorted((root / "plots").glob("*.png")):
        shutil.copyfile(png, dest / "plots" / png.name)
    return dest / "report.md"
