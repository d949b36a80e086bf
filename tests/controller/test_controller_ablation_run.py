"""The three ablations end to end at a tiny size, in one real run (embedded service, local
workers, robosuite): two SAVE arms differing in τ, 3-member ensembles scored by their first 2
and 3 members (calibration over both arms' runs: there is no Random arm), and the first arm's
final policy under two instruction variants.
Every report number is checked against values recomputed here from the run's stored records
(manifests, pool observations, ensemble folders, the paraphrase rollouts)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.stats import pearsonr, spearmanr

from uqvla.controller import load_config, run_experiment
from uqvla.controller.atomic import read_json
from uqvla.controller.pool import candidate_id, load_observation

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
TASKS = ["tabletop/lift_red_cube", "tabletop/lift_can"]
RUN = "save-t0-seed0"  # the ensemble-size rows' and the paraphrases' run


def _tiny(tmp: Path) -> Path:
    data = yaml.safe_load((CONFIGS / "smoke.yaml").read_text())
    data |= {
        "name": "ablations",
        "experiments": ["active", "calibration", "paraphrase"],
        "target_tasks": TASKS,
        "pretrain_tasks": ["tabletop/lift_green_cube"],
        "pretrain_demos_per_task": 1,
        "pool_size_per_task": 2,
        "arms": [
            {"name": "save-t0", "strategy": "save", "estimator": "vfd", "tau": 0},
            {"name": "save-t1", "strategy": "save", "estimator": "vfd", "tau": 1},
        ],
        "rounds": 1,
        "queries_per_round": 2,
        "members": 3,
        "calibration_estimators": ["vfd"],
        "calibration_ensemble_sizes": [2, 3],
        "calibration_laplace_samples": 2,
        "paraphrase": {"variants": [0, 2], "rollouts_per_task": 1},
        "training": {
            "pretrain_steps": 30,
            "finetune_steps": 10,
            "batch_size": 16,
            "warmup_steps": 2,
        },
        "evaluation": {"rollouts_per_task": 1, "max_steps": 20, "execute_steps": 10},
        "service": {"address": "embedded", "num_samples": 2, "num_steps": 3},
        "executor": {"kind": "local", "workers": 2, "camera_size": 64},
    }
    data.pop("failure")
    path = tmp / "ablations.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> tuple[Path, dict]:
    tmp = tmp_path_factory.mktemp("ablations")
    cfg = load_config(_tiny(tmp))
    root = tmp / "exp"
    run_experiment(cfg, root)
    return root, read_json(root / "report.json")


def _manifests(root: Path, run: str, rounds: int = 1) -> list[dict]:
    return [read_json(root / f"runs/{run}/round_{r:03d}/manifest.json") for r in range(rounds + 1)]


def _neg(fn, x, y) -> float:
    if np.ptp(x) == 0 or np.ptp(y) == 0:
        return math.nan
    return -float(fn(x, y)[0])


def _same(stored: float | None, want: float) -> None:
    """report.json stores NaN (an undefined correlation) as null."""
    if math.isnan(want):
        assert stored is None
    else:
        assert stored == pytest.approx(want, rel=1e-9, abs=1e-12)


@pytest.mark.slow
@pytest.mark.sim
def test_ensemble_size_rows_are_the_first_m_members_scores(run) -> None:
    from uqvla.ensemble import load_ensemble
    from uqvla.scoring import score_batch

    root, report = run
    ms = _manifests(root, RUN)
    cands = [(t, i) for t in TASKS for i in range(2)]  # pool: init states 0, 1 of each task
    obs = [load_observation(root / "pool" / f"{candidate_id(t, i)}.npz", t) for t, i in cands]
    dirs = [root / "pretrain/ensembles/pre-s0-m3", root / f"runs/{RUN}/ensembles/round_001"]
    for m, ens_dir in zip(ms, dirs, strict=True):
        members = load_ensemble(ens_dir).members
        assert len(members) == 3
        # the whole ensemble in process equals the service's (fused, batched) VFD
        for t in TASKS:
            assert m["uncertainty"]["m3:vfd"][t] == pytest.approx(
                m["uncertainty"]["vfd"][t], rel=1e-4
            )
        for size in (2, 3):
            res = score_batch(
                members[:size], obs, list(range(len(obs))), num_samples=2, num_steps=3
            )
            vfd = res.scores["vfd"].numpy()
            for k, t in enumerate(TASKS):
                want = float(np.mean(vfd[2 * k : 2 * k + 2]))
                assert m["uncertainty"][f"m{size}:vfd"][t] == pytest.approx(want, rel=1e-6)
        assert m["uncertainty"]["m2:vfd"] != m["uncertainty"]["m3:vfd"]
    es = report["ensemble_size"]
    assert es["sizes"] == [2, 3] and es["runs"] == [RUN, "save-t1-seed0"]
    sr = np.array([[mm["per_task_success"][t] for t in TASKS] for mm in ms])
    for size in ("2", "3"):
        u = np.array([[mm["uncertainty"][f"m{size}:vfd"][t] for t in TASKS] for mm in ms])
        per_run = es["by_size"][size]["per_run"][0]
        assert per_run["run"] == RUN
        for r in range(2):
            _same(per_run["neg_spearman_per_round"][r], _neg(spearmanr, u[r], sr[r]))
            _same(per_run["neg_pearson_per_round"][r], _neg(pearsonr, u[r], sr[r]))
        mine = [p["u"] for p in es["points"][size] if p["run"] == RUN]
        assert mine == pytest.approx(u.ravel().tolist())
    text = (root / "report.md").read_text()
    assert "## Ablation: ensemble size" in text and "plots/ensemble_size.png" in text
    assert (root / "plots/ensemble_size.png").stat().st_size > 0
    assert "## Ablation: ensemble size" in (root / "findings.md").read_text()


@pytest.mark.slow
@pytest.mark.sim
def test_laplace_rows_are_the_fitted_posterior_samples_scores(run) -> None:
    from uqvla.ensemble import load_ensemble
    from uqvla.scoring import score_batch

    root, report = run
    ms = _manifests(root, RUN)
    cands = [(t, i) for t in TASKS for i in range(2)]
    obs = [load_observation(root / "pool" / f"{candidate_id(t, i)}.npz", t) for t, i in cands]
    dirs = [root / "pretrain/ensembles/pre-s0-m3", root / f"runs/{RUN}/ensembles/round_001"]
    for m, ens_dir in zip(ms, dirs, strict=True):
        lap = ens_dir.with_name(ens_dir.name + "-laplace")
        manifest = read_json(lap / "ensemble.json")
        assert manifest["kind"] == "laplace" and manifest["num_samples"] == 2
        members = load_ensemble(lap).members
        assert len(members) == 2
        # the samples differ from each other (a posterior, not two copies of the MAP member)
        w = [dict(mm.named_parameters()) for mm in members]
        assert any(not bool((w[0][k] == w[1][k]).all()) for k in w[0])
        vfd = score_batch(members, obs, list(range(len(obs))), num_samples=2, num_steps=3)
        vfd = vfd.scores["vfd"].numpy()
        for k, t in enumerate(TASKS):
            want = float(np.mean(vfd[2 * k : 2 * k + 2]))
            assert m["uncertainty"]["laplace:vfd"][t] == pytest.approx(want, rel=1e-6)
        assert m["uncertainty"]["laplace:vfd"] != m["uncertainty"]["vfd"]
    cal = report["calibration"]
    assert {"vfd", "laplace:vfd"} <= set(cal["estimators"])
    assert "laplace:vfd" in cal["vs_vfd"]
    sr = np.array([[mm["per_task_success"][t] for t in TASKS] for mm in ms])
    u = np.array([[mm["uncertainty"]["laplace:vfd"][t] for t in TASKS] for mm in ms])
    per_run = next(p for p in cal["estimators"]["laplace:vfd"]["per_run"] if p["run"] == RUN)
    for r in range(2):
        _same(per_run["neg_spearman_per_round"][r], _neg(spearmanr, u[r], sr[r]))


@pytest.mark.slow
@pytest.mark.sim
def test_paraphrase_section_recomputes_from_the_rollouts(run) -> None:
    from uqvla_sim.envs import get_task

    root, report = run
    data = read_json(root / f"paraphrase/{RUN}.json")
    final = _manifests(root, RUN)[-1]
    assert data["ensemble_version"] == final["ensemble_version"]
    by_k = {v["variant"]: v for v in data["variants"]}
    assert sorted(by_k) == [0, 2]
    for k, v in by_k.items():
        assert v["instructions"] == {t: get_task(t).instructions[k] for t in TASKS}
        # one rollout per task from the evaluation state (init 2: the pool holds 0 and 1)
        assert sorted((r["task_id"], r["init_state_id"]) for r in v["rollouts"]) == [
            (t, 2) for t in sorted(TASKS)
        ]
    # canonical words: the service's scores of the run's own pool under the final ensemble
    u0 = {
        t: np.mean(
            [s for c, s in by_k[0]["candidate_vfd"].items() if by_k[0]["candidate_task"][c] == t]
        )
        for t in TASKS
    }
    for t in TASKS:
        assert u0[t] == pytest.approx(final["uncertainty"]["vfd"][t], rel=1e-6)
    # the canonical rollouts repeat the final evaluation (same states, seeds and words)
    assert {
        t: np.mean([r["success"] for r in by_k[0]["rollouts"] if r["task_id"] == t]) for t in TASKS
    } == final["per_task_success"]
    # other words, other context: the paraphrase's scores differ
    assert by_k[2]["candidate_vfd"] != by_k[0]["candidate_vfd"]
    pp = report["paraphrase"]
    for k, v in by_k.items():
        got = pp["per_run"][RUN][str(k)]
        for t in TASKS:
            rows = [r for r in v["rollouts"] if r["task_id"] == t]
            assert got["success"][t] == np.mean([r["success"] for r in rows])
            assert got["rollout_vfd"][t] == pytest.approx(
                np.mean([np.mean(r["scores"]["vfd"]) for r in rows])
            )
            cand = [s for c, s in v["candidate_vfd"].items() if v["candidate_task"][c] == t]
            assert got["vfd"][t] == pytest.approx(np.mean(cand))
        assert pp["by_variant"][str(k)]["vfd"]["ci"]["estimate"] == pytest.approx(
            np.mean([got["vfd"][t] for t in TASKS])
        )
    d = pp["vs_canonical"]["2"]["vfd"]["estimate"]
    want = np.mean([pp["per_run"][RUN]["2"]["vfd"][t] - u0[t] for t in TASKS])
    assert d == pytest.approx(want)
    assert (root / "plots/paraphrase.png").stat().st_size > 0
    assert "## Ablation: instruction paraphrases" in (root / "report.md").read_text()


@pytest.mark.slow
@pytest.mark.sim
def test_tau_sweep_section_recomputes_from_the_selections(run, tmp_path) -> None:
    root, report = run
    ts = report["tau_sweep"]
    assert ts["arms"] == ["save-t0", "save-t1"] and ts["max_entropy"] == 1.0
    for arm in ("save-t0", "save-t1"):
        sel = _manifests(root, f"{arm}-seed0")[1]["selection"]
        w = np.array([sel["task_weights"][t] for t in TASKS])
        if arm == "save-t0":
            assert w == pytest.approx([0.5, 0.5])
        else:  # eq. 12 with tau = 1: w_k = U_k / sum U
            u = np.array([sel["task_scores"][t] for t in TASKS])
            assert w == pytest.approx(u / u.sum(), rel=1e-6)
        h = float(-(w[w > 0] * np.log2(w[w > 0])).sum())
        picks = [q["task_id"] for q in sel["queries"]]
        p = np.array([picks.count(t) for t in set(picks)]) / len(picks)
        got = ts["per_run"][arm]["0"]
        assert got["weight_entropy"] == pytest.approx([h])
        assert got["pick_entropy"] == pytest.approx(float(-(p * np.log2(p)).sum()))
        assert got["distinct_tasks"] == len(set(picks))
        final = _manifests(root, f"{arm}-seed0")[1]["per_task_success"]
        assert got["final_success"] == [final[t] for t in TASKS]
    diff = ts["vs_previous_tau"]["save-t1 - save-t0"]["weight_entropy"]["estimate"]
    per = ts["per_run"]
    assert diff == pytest.approx(per["save-t1"]["0"]["weight_entropy"][0] - 1.0)
    findings = (root / "findings.md").read_text()
    assert "## Ablation: τ sweep" in findings and "not resolved at this size" in findings
    # the normal publish path carries the ablation plots
    from uqvla.cli import main

    assert main(["report", str(root), "--publish", str(tmp_path / "docs")]) == 0
    for name in ("ensemble_size", "paraphrase", "tau_pareto"):
        assert (tmp_path / "docs" / "plots" / f"{name}.png").is_file()
