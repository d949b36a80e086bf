"""The LIBERO experiment configs parse and pass the controller's loader; every task
libero_small uses, and every paper target, has a scripted expert measured at >= 80 %
(docs/libero_experts.jsonl)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from uqvla.controller.config import load_config

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("name", ["libero_small", "paper"])
def test_libero_configs_load_and_name_real_tasks(name: str) -> None:
    from uqvla_sim.envs import get_task

    cfg = load_config(ROOT / "configs" / f"{name}.yaml")
    assert cfg.name == name and cfg.suite == "libero"
    for task_id in (*cfg.target_tasks, *cfg.pretrain_tasks):
        spec = get_task(task_id)  # raises on an unknown suite / index
        cfg.init_ranges(spec.num_init_states)  # fits LIBERO's 50 init states


def _expert_trials() -> dict[str, dict[int, bool]]:
    rows = [
        json.loads(x) for x in (ROOT / "docs" / "libero_experts.jsonl").read_text().split("\n") if x
    ]
    trials: dict[str, dict[int, bool]] = {}
    for r in rows:
        trials.setdefault(r["task_id"], {})[r["trial"]] = r["success"]
    return trials


def _assert_experts_reach_80_percent(task_ids) -> None:
    trials = _expert_trials()
    for task_id in task_ids:
        done = trials.get(task_id, {})
        assert len(done) >= 5, f"{task_id}: expert measured on {len(done)} init states"
        rate = sum(done.values()) / len(done)
        assert rate >= 0.8, f"{task_id}: expert success {rate:.0%} < 80 %"


def test_libero_small_uses_only_tasks_whose_expert_reaches_80_percent() -> None:
    cfg = load_config(ROOT / "configs" / "libero_small.yaml")
    assert cfg.policy.cameras == ()  # the low-dim policy: state + object poses + language
    _assert_experts_reach_80_percent((*cfg.target_tasks, *cfg.pretrain_tasks))


def test_the_paper_targets_have_experts_at_80_percent() -> None:
    # libero_10/0 and /1 were at 6/8 and 4/8 before the experts waited for LIVING_ROOM_SCENE2's
    # thrown milk carton to land and gave each of two objects its own slot in the basket.
    cfg = load_config(ROOT / "configs" / "paper.yaml")
    _assert_experts_reach_80_percent(cfg.target_tasks)
