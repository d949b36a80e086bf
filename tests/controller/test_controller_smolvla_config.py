"""policy.kind smolvla in the config: a missing or unusable checkpoint is one clear line naming
policy.checkpoint and the fix, before any simulation; default configs are unchanged."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from pydantic import ValidationError

from uqvla.controller.config import ExperimentConfig, config_to_json, load_config
from uqvla.controller.smolvla_policy import CheckpointError, check_policy_checkpoint

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
VAR = "UQVLA_SMOLVLA_CHECKPOINT"


def _config(policy: dict, **over) -> dict:
    return {
        "name": "t",
        "suite": "tabletop",
        "target_tasks": ["tabletop/lift_red_cube", "tabletop/lift_can"],
        "arms": [{"name": "random", "strategy": "random"}],
        "policy": policy,
    } | over


def _fake_checkpoint(root: Path, cameras=("agentview", "wrist"), state=8, action=7) -> Path:
    """The files check_policy_checkpoint reads (JSON) or looks for; no weights needed."""
    root.mkdir(parents=True)
    inputs = {f"observation.images.{c}": {"type": "VISUAL", "shape": [3, 32, 32]} for c in cameras}
    inputs["observation.state"] = {"type": "STATE", "shape": [state]}
    cfg = {
        "type": "smolvla",
        "input_features": inputs,
        "output_features": {"action": {"type": "ACTION", "shape": [action]}},
    }
    (root / "config.json").write_text(json.dumps(cfg))
    for name in ("model.safetensors", "policy_preprocessor.json", "policy_postprocessor.json"):
        (root / name).write_text("{}")
    return root


def test_smolvla_without_a_checkpoint_fails_validation_naming_the_field() -> None:
    with pytest.raises(ValidationError, match="policy.checkpoint"):
        ExperimentConfig.model_validate(_config({"kind": "smolvla"}))
    with pytest.raises(ValidationError, match="policy.kind: smolvla"):
        ExperimentConfig.model_validate(_config({"checkpoint": "/x"}))


def test_missing_checkpoint_folder_fails_before_any_work(tmp_path: Path) -> None:
    from uqvla.controller.experiment import run_experiment

    missing = tmp_path / "no_such_checkpoint"
    cfg = ExperimentConfig.model_validate(_config({"kind": "smolvla", "checkpoint": str(missing)}))
    with pytest.raises(CheckpointError, match="policy.checkpoint: no such folder") as info:
        check_policy_checkpoint(cfg)
    assert str(missing) in str(info.value) and "nothing is downloaded" in str(info.value)
    with pytest.raises(CheckpointError, match="no such folder"):
        run_experiment(cfg, tmp_path / "run")
    assert not (tmp_path / "run").exists()  # failed before the run folder, so before any sim


def test_uqvla_run_refuses_a_missing_checkpoint_with_one_line(tmp_path: Path, capsys) -> None:
    from uqvla.cli import main
    from uqvla_client.exit_codes import ExitCode

    path = tmp_path / "c.json"
    path.write_text(json.dumps(_config({"kind": "smolvla", "checkpoint": str(tmp_path / "nope")})))
    code = main(["run", str(path), "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err.strip()
    assert code == ExitCode.BAD_CONFIG and len(err.splitlines()) == 1
    assert "policy.checkpoint: no such folder" in err and not (tmp_path / "run").exists()


def test_checkpoint_from_an_environment_variable(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.delenv(VAR, raising=False)
    raw = _config({"kind": "smolvla", "checkpoint": f"${{{VAR}}}"})
    with pytest.raises(CheckpointError, match=f"environment variable {VAR} is not set"):
        check_policy_checkpoint(ExperimentConfig.model_validate(raw))
    ckpt = _fake_checkpoint(tmp_path / "ckpt")
    monkeypatch.setenv(VAR, str(ckpt))
    cfg = ExperimentConfig.model_validate(raw)
    assert cfg.policy.checkpoint == str(ckpt)  # expanded, so config.json records the folder
    assert check_policy_checkpoint(cfg) == ckpt
    assert json.loads(config_to_json(cfg))["policy"]["checkpoint"] == str(ckpt)


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        ({"cameras": ("image", "image2")}, "reads cameras \\['image', 'image2'\\]"),
        ({"state": 6}, "observation.state shape \\[6\\]"),
        ({"action": 6}, "action shape \\[6\\]"),
    ],
)
def test_checkpoint_that_does_not_fit_the_suite_is_refused(tmp_path, kw, message) -> None:
    ckpt = _fake_checkpoint(tmp_path / "ckpt", **kw)
    cfg = ExperimentConfig.model_validate(_config({"kind": "smolvla", "checkpoint": str(ckpt)}))
    with pytest.raises(CheckpointError, match=message):
        check_policy_checkpoint(cfg)


def test_not_a_smolvla_checkpoint_is_refused(tmp_path: Path) -> None:
    ckpt = _fake_checkpoint(tmp_path / "ckpt")
    (ckpt / "policy_postprocessor.json").unlink()
    cfg = ExperimentConfig.model_validate(_config({"kind": "smolvla", "checkpoint": str(ckpt)}))
    with pytest.raises(CheckpointError, match="missing policy_postprocessor.json"):
        check_policy_checkpoint(cfg)
    (ckpt / "policy_postprocessor.json").write_text("{}")
    (ckpt / "config.json").write_text(json.dumps({"type": "pi0"}))
    with pytest.raises(CheckpointError, match="type 'pi0', not 'smolvla'"):
        check_policy_checkpoint(cfg)


def test_what_needs_the_default_policy_is_refused_for_smolvla() -> None:
    policy = {"kind": "smolvla", "checkpoint": "/x"}
    with pytest.raises(ValidationError, match="arms.0.strategy: 'amf'"):
        ExperimentConfig.model_validate(
            _config(policy, arms=[{"name": "amf", "strategy": "amf"}], queries_per_round=1)
        )
    with pytest.raises(ValidationError, match="failure.estimators: 'rnd_oe'"):
        ExperimentConfig.model_validate(_config(policy, experiments=["active", "failure"]))


def test_default_configs_serialize_as_before() -> None:
    """Run folders started before policy.kind existed resume: their config.json matches."""
    cfg = load_config(CONFIGS / "smoke.yaml")
    assert cfg.policy.kind == "default" and not cfg.policy.renders
    policy = json.loads(config_to_json(cfg))["policy"]
    assert "kind" not in policy and "checkpoint" not in policy


def test_paper_config_names_smolvla_members_through_a_variable(monkeypatch) -> None:
    monkeypatch.delenv(VAR, raising=False)
    cfg = load_config(CONFIGS / "paper.yaml")
    assert cfg.policy.kind == "smolvla" and cfg.policy.renders
    with pytest.raises(CheckpointError, match=VAR):
        check_policy_checkpoint(cfg)


@pytest.mark.parametrize(
    ("over", "field"),
    [
        ({"calibration_estimators": ["vfd", "entropy"]}, "calibration_estimators"),
        ({"arms": [{"name": "p", "strategy": "save", "estimator": "perplexity"}]},
         "arms.0.estimator"),
        ({"failure": {"estimators": ["vfd", "perplexity"]}}, "failure.estimators"),
    ],
)  # fmt: skip
def test_the_vlm_prefix_scores_need_smolvla_members(over: dict, field: str) -> None:
    """Entropy / Perplexity read the VLM prefix: accepted for SmolVLA members, refused for the
    default members (which have no prefix) with the field and the fix named."""
    with pytest.raises(ValidationError) as info:
        ExperimentConfig.model_validate(_config({}, **over))
    assert field in str(info.value) and "policy.kind: smolvla" in str(info.value)
    cfg = ExperimentConfig.model_validate(_config({"kind": "smolvla", "checkpoint": "/x"}, **over))
    assert cfg.policy.kind == "smolvla"
