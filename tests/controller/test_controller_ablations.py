"""The ablations' configs and report math, from hand-written run folders (no simulator):
exact −Spearman per ensemble size, entropies of the τ sweep, paraphrase deltas and the
language calibration, each against numbers computed by hand in the comments."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from pydantic import ValidationError

from uqvla.controller.atomic import read_json, write_json
from uqvla.controller.config import ExperimentConfig, config_to_json, load_config
from uqvla.controller.report_tau import entropy_bits, sweep_arms
from uqvla.controller.reports import write_reports

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
TASKS = ["t/a", "t/b", "t/c"]


def _folder(tmp: Path, **over) -> dict:
    cfg = ExperimentConfig.model_validate(
        {"name": "abl", "target_tasks": TASKS, "rounds": 1, "seeds": [0]} | over
    )
    (tmp / "config.json").write_text(config_to_json(cfg))
    return json.loads(config_to_json(cfg))


def _manifest(run: str, arm: dict, r: int, sr: list[float], **fields) -> dict:
    return {
        "run": run,
        "arm": arm,
        "round": r,
        "stage": "done",
        "per_task_success": dict(zip(TASKS, sr, strict=True)),
        "macro_success": sum(sr) / len(sr),
    } | fields


# ---- configs ----------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["ablation_ensemble_size", "ablation_paraphrase", "ablation_tau"])
def test_ablation_configs_validate(name: str) -> None:
    cfg = load_config(CONFIGS / f"{name}.yaml")
    assert cfg.name == name and len(cfg.target_tasks) == 10
    ranges = cfg.init_ranges(50)
    ids = [i for k in ("pool", "eval", "pretrain") for i in ranges[k]]
    assert len(ids) == len(set(ids))


def test_the_ablation_configs_ask_for_what_the_issue_names() -> None:
    es = load_config(CONFIGS / "ablation_ensemble_size.yaml")
    assert es.members == 5 and es.calibration_ensemble_sizes == (2, 3, 4, 5)
    assert [a.strategy for a in es.arms] == ["random"]
    pp = load_config(CONFIGS / "ablation_paraphrase.yaml")
    assert pp.paraphrase.variants == (0, 1, 2, 3, 4) and "paraphrase" in pp.experiments
    tau = load_config(CONFIGS / "ablation_tau.yaml")
    assert sorted(a.tau for a in tau.arms) == [0.0, 1.0, 2.5, 5.0]
    assert {(a.strategy, a.estimator) for a in tau.arms} == {("save", "vfd")}


def test_configs_without_ablations_write_the_config_json_they_wrote_before() -> None:
    data = json.loads(config_to_json(load_config(CONFIGS / "smoke.yaml")))
    assert "calibration_ensemble_sizes" not in data and "paraphrase" not in data
    used = json.loads(config_to_json(load_config(CONFIGS / "ablation_paraphrase.yaml")))
    assert used["paraphrase"]["variants"] == [0, 1, 2, 3, 4]


@pytest.mark.parametrize(
    ("over", "field"),
    [
        ({"members": 3, "calibration_ensemble_sizes": [2, 4]}, "calibration_ensemble_sizes"),
        ({"members": 3, "calibration_ensemble_sizes": [3, 2]}, "calibration_ensemble_sizes"),
        ({"members": 3, "calibration_ensemble_sizes": [1, 2]}, "calibration_ensemble_sizes"),
        ({"experiments": ["active"], "members": 3, "calibration_ensemble_sizes": [2, 3]},
         "calibration_ensemble_sizes"),
        ({"experiments": ["active"], "calibration_laplace_samples": 2},
         "calibration_laplace_samples"),
        ({"calibration_laplace_samples": 1}, "calibration_laplace_samples"),
        ({"calibration_laplace_samples": 2, "policy": {"kind": "smolvla", "checkpoint": "x"}},
         "calibration_laplace_samples"),
        ({"experiments": ["active", "paraphrase"]}, "paraphrase"),
        ({"paraphrase": {"variants": [0, 1]}}, "paraphrase"),
        ({"experiments": ["paraphrase"], "paraphrase": {"variants": [1, 2]}}, "variants"),
        ({"experiments": ["paraphrase"], "paraphrase": {"variants": [0]}}, "variants"),
        ({"experiments": ["paraphrase"], "paraphrase": {"arm": "nope"}}, "paraphrase.arm"),
        ({"experiments": ["paraphrase"], "paraphrase": {},
          "evaluation": {"paraphrase": 2}}, "evaluation.paraphrase"),
    ],
)  # fmt: skip
def test_bad_ablation_options_name_the_field(over: dict, field: str) -> None:
    base = {
        "name": "t",
        "target_tasks": ["a/x", "a/y"],
        "experiments": ["active", "calibration"],
        "arms": [{"name": "random", "strategy": "random"}],
    }
    with pytest.raises(ValidationError) as info:
        ExperimentConfig.model_validate(base | over)
    assert field in str(info.value)


def test_a_variant_a_task_lacks_fails_naming_the_field() -> None:
    from uqvla.controller.paraphrase import check_variants

    cfg = ExperimentConfig.model_validate(
        {
            "name": "t",
            "target_tasks": ["tabletop/lift_red_cube", "tabletop/lift_can"],
            "experiments": ["active", "paraphrase"],
            "arms": [{"name": "random", "strategy": "random"}],
            "paraphrase": {"variants": [0, 5]},  # the suite has 0..4
        }
    )
    with pytest.raises(ValueError, match=r"paraphrase.variants: tabletop/lift_red_cube has 5"):
        check_variants(cfg)


# ---- ensemble size ----------------------------------------------------------------------------


def test_ensemble_size_section_exact_spearman_per_m(tmp_path: Path) -> None:
    _folder(
        tmp_path,
        experiments=["active", "calibration"],
        arms=[{"name": "random", "strategy": "random", "tau": 0}],
        members=3,
        calibration_ensemble_sizes=[2, 3],
        calibration_estimators=["vfd"],
    )
    arm = {"name": "random", "strategy": "random"}
    # round 0: SR ranks (1,2,3); m2 U (3,2,1): rho = -1 -> -rho = 1; m3 U (1,2,3): -rho = -1
    # round 1: SR (0.9,0.1,0.4) ranks (3,1,2); m2 U (1,3,2): sum d^2 = 8, rho = 1 - 48/24 = -1
    #   -> -rho = 1; m3 U (2,3,1): d = (-1,2,-1), sum d^2 = 6, rho = 1 - 36/24 = -0.5 -> 0.5
    rounds = [
        ([0.2, 0.5, 0.9], [3.0, 2.0, 1.0], [1.0, 2.0, 3.0]),
        ([0.9, 0.1, 0.4], [1.0, 3.0, 2.0], [2.0, 3.0, 1.0]),
    ]
    for r, (sr, m2, m3) in enumerate(rounds):
        u = {"vfd": m3, "m2:vfd": m2, "m3:vfd": m3}
        u = {k: dict(zip(TASKS, v, strict=True)) for k, v in u.items()}
        write_json(
            tmp_path / f"runs/random-seed0/round_{r:03d}/manifest.json",
            _manifest("random-seed0", arm, r, sr, uncertainty=u),
        )
    write_reports(tmp_path)
    es = read_json(tmp_path / "report.json")["ensemble_size"]
    assert es["sizes"] == [2, 3] and es["reference"] == 2
    assert es["by_size"]["2"]["per_run"][0]["neg_spearman_per_round"] == pytest.approx([1.0, 1.0])
    assert es["by_size"]["3"]["per_run"][0]["neg_spearman_per_round"] == pytest.approx([-1.0, 0.5])
    assert es["by_size"]["3"]["neg_spearman"][0] == pytest.approx(-0.25)
    # M = 2 minus M = 3 by round: (2, 0.5), mean 1.25; one seed: too few to rank
    assert es["vs_smallest"]["3"]["neg_spearman"]["estimate"] == pytest.approx(1.25)
    findings = (tmp_path / "findings.md").read_text()
    assert "M = 2 vs M = 3, −Spearman: not resolved at this size" in findings
    assert (tmp_path / "plots/ensemble_size.png").is_file()
    assert "| 3 | -0.25" in (tmp_path / "report.md").read_text()


# ---- tau sweep --------------------------------------------------------------------------------


def test_entropy_bits_hand_cases() -> None:
    assert entropy_bits([1, 1, 1, 1]) == pytest.approx(2.0)
    assert entropy_bits([0.5, 0.25, 0.25]) == pytest.approx(1.5)
    assert entropy_bits([3, 0, 0]) == 0.0
    assert entropy_bits([3, 1]) == pytest.approx(-(0.75 * math.log2(0.75) + 0.25 * math.log2(0.25)))
    with pytest.raises(ValueError, match="weights"):
        entropy_bits([0, 0])
    with pytest.raises(ValueError, match="weights"):
        entropy_bits([1, -1])


def test_the_sweep_is_the_save_group_with_several_taus() -> None:
    arms = [
        {"name": "random", "strategy": "random", "estimator": "vfd", "tau": 0},
        {"name": "b", "strategy": "save", "estimator": "vfd", "tau": 2.5},
        {"name": "a", "strategy": "save", "estimator": "vfd", "tau": 0},
        {"name": "gu", "strategy": "save", "estimator": "gu", "tau": 1},
    ]
    assert [a["name"] for a in sweep_arms({"arms": arms})] == ["a", "b"]
    assert sweep_arms({"arms": arms[:1] + arms[3:]}) == []


def _tau_manifests(root: Path, seed: int) -> None:
    uniform = dict.fromkeys(TASKS, 1 / 3)
    plans = {
        "save-t0": [(uniform, ["t/a", "t/b"]), (uniform, ["t/c", "t/a"])],
        "save-t1": [
            (dict(zip(TASKS, [0.5, 0.25, 0.25], strict=True)), ["t/a", "t/a"]),
            (dict(zip(TASKS, [1.0, 0.0, 0.0], strict=True)), ["t/a", "t/b"]),
        ],
    }
    final = {"save-t0": [0.0, 0.5, 0.5], "save-t1": [1.0, 0.5, 0.0 + 0.25 * seed]}
    for name, plan in plans.items():
        arm = {"name": name, "strategy": "save", "estimator": "vfd", "tau": float(name[-1])}
        run = f"{name}-seed{seed}"
        ms = [_manifest(run, arm, 0, [0.0, 0.0, 0.0])]
        for r, (w, picks) in enumerate(plan, start=1):
            sel = {
                "task_weights": w,
                "queries": [
                    {"query_id": f"q{r}{i}", "candidate_id": f"c{i}", "task_id": t,
                     "init_state_id": 0} for i, t in enumerate(picks)
                ],
            }  # fmt: skip
            sr = final[name] if r == 2 else [0.0, 0.0, 0.0]
            ms.append(_manifest(run, arm, r, sr, selection=sel))
        for m in ms:
            write_json(root / f"runs/{run}/round_{m['round']:03d}/manifest.json", m)


def test_tau_sweep_section_exact_entropies_and_differences(tmp_path: Path) -> None:
    _folder(
        tmp_path,
        arms=[
            {"name": "save-t0", "strategy": "save", "estimator": "vfd", "tau": 0},
            {"name": "save-t1", "strategy": "save", "estimator": "vfd", "tau": 1},
        ],
        rounds=2,
        seeds=[0, 1],
    )
    for seed in (0, 1):
        _tau_manifests(tmp_path, seed)
    write_reports(tmp_path)
    ts = read_json(tmp_path / "report.json")["tau_sweep"]
    assert ts["arms"] == ["save-t0", "save-t1"] and ts["max_entropy"] == pytest.approx(math.log2(3))
    t0, t1 = ts["per_run"]["save-t0"]["0"], ts["per_run"]["save-t1"]["0"]
    assert t0["weight_entropy"] == pytest.approx([math.log2(3)] * 2)
    assert t1["weight_entropy"] == pytest.approx([1.5, 0.0])
    # t0 picks a, b, c, a: counts (2, 1, 1) -> 1.5 bits; t1 picks a, a, a, b: (3, 1) -> 0.8113
    assert t0["pick_entropy"] == pytest.approx(1.5) and t0["distinct_tasks"] == 3
    assert t1["pick_entropy"] == pytest.approx(0.811278, abs=1e-6) and t1["distinct_tasks"] == 2
    e1 = ts["by_arm"]["save-t1"]
    assert e1["weight_entropy"]["ci"]["estimate"] == pytest.approx(0.75)
    # final SR: seed 0 (1, .5, 0) -> 0.5, seed 1 (1, .5, .25) -> 0.5833; mean 0.541667
    assert e1["final_success"]["ci"]["estimate"] == pytest.approx(0.541667, abs=1e-6)
    assert e1["final_success"]["mean_std"][1] == pytest.approx(0.0589256, abs=1e-6)
    d = ts["vs_previous_tau"]["save-t1 - save-t0"]
    assert d["weight_entropy"]["estimate"] == pytest.approx(0.75 - math.log2(3))
    assert d["weight_entropy"]["n_units"] == 4 and d["seeds"] == [0, 1]
    # SR differences by task: seed 0 (1, 0, -.5), seed 1 (1, 0, -.25) -> mean 0.208333
    assert d["final_success"]["estimate"] == pytest.approx(0.208333, abs=1e-6)
    findings = (tmp_path / "findings.md").read_text()
    assert "save-t1 vs save-t0, task-weight entropy: not resolved at this size" in findings
    assert "4 values < 8" in findings
    assert (tmp_path / "plots/tau_pareto.png").is_file()


# ---- paraphrases -----------------------------------------------------------------------------


def _rollout(task: str, ok: bool, vfd: list[float]) -> dict:
    return {"task_id": task, "init_state_id": 0, "success": ok, "steps": 5, "scores": {"vfd": vfd}}


def test_paraphrase_section_exact_deltas_and_language_calibration(tmp_path: Path) -> None:
    tasks = ["t/a", "t/b"]
    _folder(
        tmp_path,
        target_tasks=tasks,
        experiments=["active", "paraphrase"],
        arms=[{"name": "random", "strategy": "random"}],
        paraphrase={"variants": [0, 1, 2], "rollouts_per_task": 2},
    )
    # pool VFD U per (variant, task): a: 2, 3, 5 (candidates (1,3), (3,3), (4,6)); b: 4, 4, 4
    # success per (variant, task): a: 1, .5, 0; b: .5, .5, 1
    cands = {"a0": "t/a", "a1": "t/a", "b0": "t/b", "b1": "t/b"}
    pools = [
        {"a0": 1.0, "a1": 3.0, "b0": 4.0, "b1": 4.0},
        {"a0": 3.0, "a1": 3.0, "b0": 2.0, "b1": 6.0},
        {"a0": 4.0, "a1": 6.0, "b0": 5.0, "b1": 3.0},
    ]
    outcomes = [
        {"t/a": (True, True), "t/b": (True, False)},
        {"t/a": (True, False), "t/b": (False, True)},
        {"t/a": (False, False), "t/b": (True, True)},
    ]
    variants = []
    for k in range(3):
        rollouts = [_rollout(t, ok, [1.0 + k, 3.0 + k]) for t in tasks for ok in outcomes[k][t]]
        variants.append(
            {
                "variant": k,
                "instructions": {t: f"words {k} for {t}" for t in tasks},
                "candidate_vfd": pools[k],
                "candidate_task": cands,
                "rollouts": rollouts,
            }
        )
    write_json(
        tmp_path / "paraphrase/random-seed0.json",
        {"run": "random-seed0", "ensemble_version": "v", "variants": variants},
    )
    write_reports(tmp_path)
    pp = read_json(tmp_path / "report.json")["paraphrase"]
    got = pp["per_run"]["random-seed0"]
    assert got["2"]["vfd"] == {"t/a": 5.0, "t/b": 4.0}
    assert got["1"]["success"] == {"t/a": 0.5, "t/b": 0.5}
    assert got["2"]["rollout_vfd"] == {"t/a": 4.0, "t/b": 4.0}  # mean of (3, 5)
    assert pp["by_variant"]["0"]["success"]["ci"]["estimate"] == pytest.approx(0.75)
    # P2 - canonical: success (0 - 1, 1 - .5) -> -0.25; VFD (5 - 2, 4 - 4) -> 1.5
    assert pp["vs_canonical"]["2"]["success"]["estimate"] == pytest.approx(-0.25)
    assert pp["vs_canonical"]["2"]["vfd"]["estimate"] == pytest.approx(1.5)
    assert pp["vs_canonical"]["1"]["rollout_vfd"]["estimate"] == pytest.approx(1.0)
    # language calibration: a: U (2, 3, 5) vs SR (1, .5, 0): rho = -1 -> 1; b: U constant: NaN
    lc = pp["language_calibration"]
    assert lc["per_run_neg_spearman"]["random-seed0"][0] == pytest.approx(1.0)
    assert lc["per_run_neg_spearman"]["random-seed0"][1] is None  # NaN, stored as null
    assert lc["neg_spearman_ci"]["estimate"] == pytest.approx(1.0)
    assert lc["neg_spearman_ci"]["n_units"] == 1
    findings = (tmp_path / "findings.md").read_text()
    assert "P2 vs canonical, success: not resolved at this size" in findings
    assert "VFD's −Spearman across instruction variants: not resolved at this size" in findings
    text = (tmp_path / "report.md").read_text()
    assert "| P2 |" in text and "plots/paraphrase.png" in text
    assert (tmp_path / "plots/paraphrase.png").is_file()


def test_undefined_correlations_still_give_every_section_plot_and_finding(tmp_path: Path) -> None:
    """A policy that fails everywhere (the tiny run's case): every correlation is undefined,
    stored as null; the tables, plots and findings say so instead of failing."""
    _folder(
        tmp_path,
        experiments=["active", "calibration", "paraphrase"],
        arms=[{"name": "random", "strategy": "random", "tau": 0}],
        members=3,
        calibration_ensemble_sizes=[2, 3],
        calibration_estimators=["vfd"],
        paraphrase={"variants": [0, 1], "rollouts_per_task": 1},
    )
    arm = {"name": "random", "strategy": "random"}
    for r in range(2):
        u = {
            k: dict(zip(TASKS, [1.0, 2.0, 3.0 + r], strict=True))
            for k in ("vfd", "m2:vfd", "m3:vfd")
        }
        write_json(
            tmp_path / f"runs/random-seed0/round_{r:03d}/manifest.json",
            _manifest("random-seed0", arm, r, [0.0, 0.0, 0.0], uncertainty=u),
        )
    cands = {f"c{i}": t for i, t in enumerate(TASKS)}
    variants = [
        {
            "variant": k,
            "instructions": dict.fromkeys(TASKS, f"w{k}"),
            "candidate_vfd": {c: 1.0 + k + i for i, c in enumerate(cands)},
            "candidate_task": cands,
            "rollouts": [_rollout(t, False, [1.0]) for t in TASKS],
        }
        for k in (0, 1)
    ]
    write_json(
        tmp_path / "paraphrase/random-seed0.json",
        {"run": "random-seed0", "ensemble_version": "v", "variants": variants},
    )
    write_reports(tmp_path)
    report = read_json(tmp_path / "report.json")
    assert report["ensemble_size"]["by_size"]["2"]["neg_spearman"] is None
    assert report["paraphrase"]["language_calibration"]["neg_spearman_ci"]["estimate"] is None
    for name in ("ensemble_size", "paraphrase"):
        assert (tmp_path / f"plots/{name}.png").stat().st_size > 0
    findings = (tmp_path / "findings.md").read_text()
    assert "M = 2 vs M = 3, −Spearman: not resolved at this size (—" in findings
    assert "| 2 | — [—] |" in (tmp_path / "report.md").read_text()
