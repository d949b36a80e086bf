"""A rerun continues a folder only with its config, whichever later fields its config.json holds.

`executor.overlap_pool_scores` and `service.torch_threads` came after the published `small`
study's folder was started and were written into config.json from then on; folders of either
kind must resume, and any other difference must still refuse.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from uqvla.controller.config import config_to_json, load_config
from uqvla.controller.experiment import _check_config

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def _folder(tmp_path: Path, data: dict) -> Path:
    (tmp_path / "config.json").write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")
    return tmp_path


def _today(name: str = "small.yaml") -> dict:
    return json.loads(config_to_json(load_config(CONFIGS / name)))


def test_a_folder_written_before_the_later_fields_resumes(tmp_path) -> None:
    before = _today()
    del before["executor"]["overlap_pool_scores"], before["service"]["torch_threads"]
    root = _folder(tmp_path, before)
    _check_config(root, load_config(CONFIGS / "small.yaml"))  # no error
    assert json.loads((root / "config.json").read_text()) == before  # the file is kept as it was


def test_a_folder_written_with_them_resumes(tmp_path) -> None:
    root = _folder(tmp_path, _today())
    _check_config(root, load_config(CONFIGS / "small.yaml"))


@pytest.mark.parametrize(
    ("section", "key", "value"),
    [
        ("executor", "overlap_pool_scores", False),  # a later field away from its default
        ("executor", "overlap_pool_renders", False),
        ("service", "torch_threads", 1),
        ("training", "finetune_steps", 801),  # any other field
        ("executor", "workers", 3),
    ],
)
def test_any_other_difference_refuses(tmp_path, section, key, value) -> None:
    stored = _today()
    stored[section][key] = value
    root = _folder(tmp_path, stored)
    with pytest.raises(ValueError, match="different config"):
        _check_config(root, load_config(CONFIGS / "small.yaml"))


def test_a_config_json_that_is_not_a_config_refuses(tmp_path) -> None:
    for text in ("{", "[1]"):
        (tmp_path / "config.json").write_text(text)
        with pytest.raises(ValueError, match="different config"):
            _check_config(tmp_path, load_config(CONFIGS / "smoke.yaml"))
