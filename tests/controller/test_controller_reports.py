"""Reports from hand-written manifests: exact calibration / sample-efficiency / failure numbers."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from uqvla.controller.atomic import read_json, write_json
from uqvla.controller.config import ExperimentConfig, config_to_json
from uqvla.controller.reports import write_reports

TASKS = ["t/a", "t/b", "t/c"]


def _config(tmp: Path) -> dict:
    cfg = ExperimentConfig.model_validate(
        {
            "name": "rep",
            "experiments": ["active", "calibration", "failure"],
            "target_tasks": TASKS,
            "arms": [
                {"name": "random", "strategy": "random"},
                {"name": "save-vfd", "strategy": "save", "tau": 2.5},
            ],
            "rounds": 3,
            "calibration_estimators": ["vfd", "gu"],
            "failure": {"estimators": ["vfd"], "quantiles": [0.5]},
        }
    )
    (tmp / "config.json").write_text(config_to_json(cfg))
    return json.loads(config_to_json(cfg))


def _manifest(run: str, arm: str, strategy: str, r: int, sr: list[float], u: dict) -> dict:
    return {
        "run": run,
        "arm": {"name": arm, "strategy": strategy},
        "round": r,
        "stage": "done",
        "per_task_success": dict(zip(TASKS, sr, strict=True)),
        "macro_success": sum(sr) / len(sr),
        "uncertainty": {est: dict(zip(TASKS, vals, strict=True)) for est, vals in u.items()},
    }


def _write_runs(root: Path) -> None:
    # random: VFD perfectly anti-ranked with success every round (-rho = 1); GU perfectly ranked
    # with success (-rho = -1). Macro SR curve 1/8, 2/8, 3/8, 4/8 (exact in binary).
    for r in range(4):
        m = 0.125 * (r + 1)
        sr = [m - 0.125, m, m + 0.125]
        u = {"vfd": [3.0, 2.0, 1.0], "gu": [1.0, 2.0, 4.0]}
        write_json(
            root / f"runs/random-seed0/round_{r:03d}/manifest.json",
            _manifest("random-seed0", "random", "random", r, sr, u),
        )
    # save-vfd is one level ahead after round 0: SR 1/8, 3/8, 4/8, 5/8
    for r, m in enumerate([0.125, 0.375, 0.5, 0.625]):
        sr = [m - 0.125, m, m + 0.125]
        u = {"vfd": [3.0, 2.0, 1.0], "gu": [1.0, 2.0, 4.0]}
        write_json(
            root / f"runs/save-vfd-seed0/round_{r:03d}/manifest.json",
            _manifest("save-vfd-seed0", "save-vfd", "save", r, sr, u),
        )
    # a round still in progress is ignored
    write_json(root / "runs/save-vfd-seed0/round_004/manifest.json", {"stage": "select"})


def _write_failure(root: Path) -> None:
    def ro(task: str, ok: bool, scores: list[float]) -> dict:
        return {"task_id": task, "success": ok, "steps": len(scores), "scores": {"vfd": scores}}

    # maxima 2, 4 -> the q = 0.5 threshold is 3
    cal = [ro("t/a", True, [1.0, 2.0]), ro("t/a", True, [1.0, 4.0])]
    test = [
        ro("t/a", False, [1.0, 5.0]),  # detected at decision 1 of longest 2 -> DT = 1
        ro("t/a", False, [4.0, 1.0]),  # detected at 0 -> DT = 0
        ro("t/a", True, [1.0, 2.0]),  # TN
        ro("t/a", True, [3.5, 1.0]),  # FP
    ]
    write_json(
        root / "failure/save-vfd-seed0.json",
        {"run": "save-vfd-seed0", "failure_calibration": cal, "failure_test": test},
    )


@pytest.fixture()
def folder(tmp_path: Path) -> Path:
    _config(tmp_path)
    _write_runs(tmp_path)
    _write_failure(tmp_path)
    return tmp_path


def test_every_report_file_is_written(folder: Path) -> None:
    report = write_reports(folder)
    assert report == folder / "report.md"
    for name in (
        "report.md",
        "report.json",
        "plots/learning_curves.png",
        "plots/calibration_scatter.png",
        "plots/failure_detection.png",
    ):
        assert (folder / name).is_file() and (folder / name).stat().st_size > 0, name
    text = report.read_text()
    assert (
        "## Calibration" in text
        and "## Active fine-tuning" in text
        and "## Failure detection" in text
    )


def test_calibration_numbers(folder: Path) -> None:
    write_reports(folder)
    cal = read_json(folder / "report.json")["calibration"]
    assert cal["runs"] == ["random-seed0"]  # Table 1 uses random acquisition
    assert cal["estimators"]["vfd"]["neg_spearman"][0] == pytest.approx(1.0)
    assert cal["estimators"]["gu"]["neg_spearman"][0] == pytest.approx(-1.0)
    # Pearson of (3,2,1) vs (s, s+.1, s+.2) is exactly -1 -> -r = 1
    assert cal["estimators"]["vfd"]["neg_pearson"][0] == pytest.approx(1.0)
    assert len(cal["estimators"]["vfd"]["per_run"][0]["neg_spearman_per_round"]) == 4


def test_active_numbers(folder: Path) -> None:
    write_reports(folder)
    act = read_json(folder / "report.json")["active"]
    assert act["final_success"]["random"][0] == pytest.approx(0.5)
    assert act["final_success"]["save-vfd"][0] == pytest.approx(0.625)
    # random SR at r1 = 1, 2, 3 is 2/8, 3/8, 4/8; save-vfd first reaches them at rounds 1, 1, 2
    # -> savings 0, 1 - 1/2, 1 - 2/3 -> mean (0 + .5 + .3333) / 3
    assert act["fewer_samples"]["save-vfd vs random"][0] == pytest.approx((0.5 + 1 / 3) / 3)
    assert act["fewer_samples"]["random vs save-vfd"][0] == pytest.approx(0.0)
    rtt = act["rounds_to_threshold"]["save-vfd"]
    assert rtt["0.4"]["mean"] == 2 and rtt["0.8"]["mean"] is None


def test_failure_numbers(folder: Path) -> None:
    write_reports(folder)
    fd = read_json(folder / "report.json")["failure"]["estimators"]["vfd"]
    summary = fd["per_run"][0]["summary"]
    q = summary["per_quantile"]["0.5"]
    assert (q["tpr"], q["tnr"], q["accuracy"]) == pytest.approx((1.0, 0.5, 0.75))
    assert q["detection_time"] == pytest.approx(0.5)
    assert q["twa"] == pytest.approx(0.5 * ((0.0 + 1.0) / 2 + 0.5))


def test_report_regenerates_identically(folder: Path) -> None:
    write_reports(folder)
    first = (folder / "report.json").read_text()
    from uqvla.cli import main

    assert main(["report", str(folder)]) == 0
    assert (folder / "report.json").read_text() == first


def test_report_refuses_a_non_experiment_folder(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="config.json"):
        write_reports(tmp_path)


def test_publish_copies_a_self_contained_report(folder: Path, tmp_path_factory) -> None:
    import re

    from uqvla.cli import main

    dest = tmp_path_factory.mktemp("docs") / "study"
    assert main(["report", str(folder), "--publish", str(dest)]) == 0
    text = (dest / "report.md").read_text()
    assert text == (folder / "report.md").read_text()
    assert (dest / "report.json").read_text() == (folder / "report.json").read_text()
    assert (dest / "config.json").read_text() == (folder / "config.json").read_text()
    links = re.findall(r"\]\((plots/[^)]+\.png)\)", text)
    assert len(links) == 3
    for link in links:  # every image the Markdown shows is there, byte for byte
        assert (dest / link).read_bytes() == (folder / link).read_bytes()
    assert not (dest / "runs").exists()  # manifests and datasets stay in the run folder
