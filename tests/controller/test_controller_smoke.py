"""The smoke experiment end to end: embedded service, real workers, robosuite, every report file."""

from __future__ import annotations

from pathlib import Path

import pytest

from uqvla.controller import load_config, run_experiment
from uqvla.controller.atomic import read_json
from uqvla.controller.datasets import published_keys
from uqvla_sim.dataset import episode_metadata

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
REPORT_FILES = (
    "report.md",
    "findings.md",
    "report.json",
    "plots/learning_curves.png",
    "plots/calibration_scatter.png",
    "plots/failure_detection.png",
)
DASHBOARD_KEYS = (  # the dashboard's view of uqvla.round_manifest.RoundManifest
    "format",
    "round",
    "ensemble_version",
    "num_demos",
    "strategy",
    "estimator",
    "tau",
    "per_task_success",
    "macro_success",
    "per_task_uncertainty",
)


@pytest.mark.slow
@pytest.mark.sim
def test_smoke_experiment_end_to_end(tmp_path: Path) -> None:
    cfg = load_config(CONFIGS / "smoke.yaml")
    root = tmp_path / "smoke"
    report = run_experiment(cfg, root)
    assert report == root / "report.md"
    for name in REPORT_FILES:
        assert (root / name).stat().st_size > 0, name

    for arm in cfg.arms:
        run = f"{arm.name}-seed0"
        manifests = [
            read_json(root / f"runs/{run}/round_{r:03d}/manifest.json")
            for r in range(cfg.rounds + 1)
        ]
        collected = []
        for r, m in enumerate(manifests):
            assert m["stage"] == "done" and m["round"] == r
            for key in DASHBOARD_KEYS:
                assert key in m, key
            assert set(m["per_task_success"]) == set(cfg.target_tasks)
            assert set(m["uncertainty"]) >= set(cfg.calibration_estimators)
            if r == 0:
                continue
            sel = m["selection"]
            assert len(sel["queries"]) == cfg.queries_per_round
            assert set(sel["task_weights"]) == set(cfg.target_tasks)
            assert m["versions"] == {
                "selected_with": manifests[r - 1]["versions"]["ensemble"],
                "ensemble": f"{run}-r{r:03d}",
            }
            assert m["training"]["steps"] == cfg.training.finetune_steps
            collected += m["collection"]["collected"]
            # training used every demo acquired so far (D_new^(<=r)), in manifest order
            assert m["training"]["query_ids"] == collected
        # the dashboard reads these manifests without complaint
        from uqvla.server.dashboard_routes import read_rounds

        dash = read_rounds(root / "runs" / run)
        assert dash["errors"] == [] and [x["round"] for x in dash["rounds"]] == list(
            range(cfg.rounds + 1)
        )
        assert not list((root / "runs" / run).glob("round_*/manifest.partial.json"))
        # D_new holds exactly the collected demos, once each, from the selected init states
        d_new = root / f"runs/{run}/d_new"
        meta = episode_metadata(d_new)
        assert sorted(row["query_id"] for row in meta) == sorted(collected)
        assert published_keys(d_new) == set(collected)
        queries = {q["query_id"]: q for m in manifests[1:] for q in m["selection"]["queries"]}
        for row in meta:
            assert row["task_id"] == queries[row["query_id"]]["task_id"]

    failure = read_json(root / f"failure/{cfg.arms[0].name}-seed0.json")
    # calibration: until N successes per task, bounded, from its own fresh init states
    ranges = cfg.init_ranges(50)
    status = failure["calibration_status"]
    # test rollouts only for tasks whose calibration reached N (the others are not scored)
    calibrated = {task for task, st in status.items() if st["reached"]}
    assert {r["task_id"] for r in failure["failure_test"]} == calibrated
    assert len(failure["failure_test"]) == cfg.failure.test_rollouts_per_task * len(calibrated)
    assert all(set(r["scores"]) == set(cfg.failure.estimators) for r in failure["failure_test"])
    assert set(status) == set(cfg.target_tasks)
    for task, st in status.items():
        rows = [r for r in failure["failure_calibration"] if r["task_id"] == task]
        assert st["tries"] == len(rows) <= cfg.failure.calibration_budget
        assert st["successes"] == sum(r["success"] for r in rows)
        assert st["reached"] == (st["successes"] >= cfg.failure.calibration_successes)
        if not st["reached"]:
            assert st["tries"] == cfg.failure.calibration_budget and not any(
                r["used"] for r in rows
            )
    cal_ids = {r["init_state_id"] for r in failure["failure_calibration"]}
    assert cal_ids <= set(ranges["failure_calibration"])
    assert not cal_ids & {r["init_state_id"] for r in failure["failure_test"]}
    # the diversity arm ran and continued one ranking: no candidate picked twice
    div = [
        q["candidate_id"]
        for r in range(1, cfg.rounds + 1)
        for q in read_json(root / f"runs/diversity-seed0/round_{r:03d}/manifest.json")["selection"][
            "queries"
        ]
    ]
    assert len(div) == cfg.rounds * cfg.queries_per_round == len(set(div))
    text = report.read_text()
    for section in ("## Active fine-tuning", "## Calibration", "## Failure detection"):
        assert section in text

    # a rerun of the finished experiment redoes nothing and rewrites the same report
    before = (root / "report.json").read_text()
    run_experiment(cfg, root)
    assert (root / "report.json").read_text() == before
