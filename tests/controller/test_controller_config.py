"""Config parsing: the shipped configs load, bad input names its field, init states never overlap."""

from __future__ import annotations

from pathlib import Path

import pytest
from pydantic import ValidationError

from uqvla.controller.config import ExperimentConfig, load_config

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def _minimal(**over) -> dict:
    base = {
        "name": "t",
        "target_tasks": ["a/x", "a/y"],
        "arms": [{"name": "random", "strategy": "random"}],
    }
    return base | over


@pytest.mark.parametrize("name", ["smoke", "main", "small", "paper"])
def test_shipped_configs_validate(name: str) -> None:
    cfg = load_config(CONFIGS / f"{name}.yaml")
    assert cfg.name == name
    ranges = cfg.init_ranges(50)
    disjoint = [ranges[k] for k in ("pool", "eval", "pretrain", "failure_calibration")]
    ids = [i for r in disjoint for i in r]
    assert len(ids) == len(set(ids)), "pool/eval/pretrain/calibration init states overlap"
    assert set(ranges["failure_test"]) <= set(ranges["eval"]) | set(range(50))


def test_paper_config_has_the_paper_hyperparameters() -> None:
    cfg = load_config(CONFIGS / "paper.yaml")
    assert (cfg.rounds, cfg.queries_per_round, cfg.evaluation.rollouts_per_task) == (15, 5, 30)
    assert cfg.training.lam == 0.5 and cfg.training.finetune_steps == 4000
    assert {a.name: a.tau for a in cfg.arms}["save-vfd"] == 2.5


@pytest.mark.parametrize(
    ("over", "field"),
    [
        ({"rounds": 0}, "rounds"),
        ({"arms": [{"name": "a", "strategy": "greedy"}]}, "arms.0.strategy"),
        ({"arms": [{"name": "a", "estimator": "entropy"}]}, "arms.0.estimator"),
        ({"target_tasks": ["a/x"]}, "target_tasks"),
        ({"training": {"lam": 1.5}}, "training.lam"),
        ({"service": {"address": "localhost:50051"}}, "service.address"),
        ({"bogus": 1}, "bogus"),
        ({"executor": {"demos_per_append": 0}}, "executor.demos_per_append"),
        ({"training": {"fused_optimizer": "maybe"}}, "training.fused_optimizer"),
    ],
)
def test_bad_values_name_the_field(over: dict, field: str) -> None:
    with pytest.raises(ValidationError) as info:
        ExperimentConfig.model_validate(_minimal(**over))
    assert field in str(info.value)


def test_duplicate_arms_and_task_overlap_are_refused() -> None:
    arms = [{"name": "a"}, {"name": "a"}]
    with pytest.raises(ValidationError, match="duplicate arm"):
        ExperimentConfig.model_validate(_minimal(arms=arms))
    with pytest.raises(ValidationError, match="overlap"):
        ExperimentConfig.model_validate(_minimal(pretrain_tasks=["a/x"]))


def test_config_is_frozen_and_init_budget_checked() -> None:
    cfg = ExperimentConfig.model_validate(_minimal(pool_size_per_task=40))
    with pytest.raises(ValidationError):
        cfg.rounds = 3  # type: ignore[misc]
    with pytest.raises(ValueError, match="init states per task"):
        cfg.init_ranges(50)  # 40 pool + 30 eval + 1 pretrain > 50


def test_json_config_loads(tmp_path: Path) -> None:
    import json

    path = tmp_path / "c.json"
    path.write_text(json.dumps(_minimal()))
    assert load_config(path).arms[0].strategy == "random"
    with pytest.raises(FileNotFoundError, match="config"):
        load_config(tmp_path / "missing.yaml")


def test_uqvla_run_rejects_a_bad_config_naming_the_field(tmp_path: Path, capsys) -> None:
    from uqvla.cli import main
    from uqvla_client.exit_codes import ExitCode

    path = tmp_path / "bad.yaml"
    path.write_text("name: x\ntarget_tasks: [a/x, a/y]\narms: [{name: r, strategy: greedy}]\n")
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == ExitCode.BAD_CONFIG
    assert "arms.0.strategy" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_exclude_previous_needs_a_pool_that_lasts_every_round() -> None:
    # 2 tasks x 3 candidates = 6; 4 rounds x 2 picks without repeats would need 8
    over = {"pool_size_per_task": 3, "rounds": 4, "queries_per_round": 2}
    with pytest.raises(ValidationError, match="queries_per_round"):
        ExperimentConfig.model_validate(_minimal(**over, exclude_previous=True))
    # repeats allowed (the paper's default): fine; a diversity arm recycles its oldest picks
    ExperimentConfig.model_validate(_minimal(**over))
    ExperimentConfig.model_validate(_minimal(**over, arms=[{"name": "d", "strategy": "diversity"}]))


def test_amf_is_an_arm_and_its_prefill_must_fit_one_round() -> None:
    arms = [{"name": "amf", "strategy": "amf"}]
    cfg = ExperimentConfig.model_validate(_minimal(arms=arms, queries_per_round=2))
    assert cfg.arms[0].strategy == "amf"
    with pytest.raises(ValidationError, match=r"arms\.0\.strategy: 'amf' prefills"):
        ExperimentConfig.model_validate(_minimal(arms=arms, queries_per_round=3))
    assert "amf" in [a.strategy for a in load_config(CONFIGS / "smoke.yaml").arms]


def test_training_settings_reach_the_trainer() -> None:
    from uqvla.controller.training import train_config

    cfg = ExperimentConfig.model_validate(_minimal())
    assert cfg.training.fused_optimizer and cfg.executor.demos_per_append == 8
    assert train_config(cfg, 10, 3).fused_optimizer
    loop = ExperimentConfig.model_validate(_minimal(training={"fused_optimizer": False}))
    assert not train_config(loop, 10, 3).fused_optimizer
