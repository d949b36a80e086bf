"""Failure calibration collects N successes per task from fresh init states, bounded."""

from __future__ import annotations

import pytest

from uqvla.controller.config import ExperimentConfig
from uqvla.controller.failure_calibration import collect_calibration

# Which calibration init states succeed, per task.
WINS = {
    "always": set(range(100)),
    "some": {1, 4, 6, 7, 9},
    "never": set(),
}


class Recorder:
    """Runs a wave by looking the outcome up, and remembers every wave it was given."""

    def __init__(self, offset: int = 0) -> None:
        self.offset = offset  # init-state id of WINS' state 0
        self.waves: list[list[tuple[str, int]]] = []

    def __call__(self, batch: list[tuple[str, int]]) -> list[dict]:
        self.waves.append(list(batch))
        return [
            {"task_id": t, "init_state_id": i, "success": i - self.offset in WINS[t], "steps": 5}
            for t, i in reversed(batch)  # results may come back in any order
        ]


def test_collects_until_n_successes_and_reports_short_tasks() -> None:
    ids = range(30, 42)  # the config's calibration range: 12 = 4 N fresh states
    run = Recorder(offset=30)
    rollouts, status = collect_calibration(["always", "some", "never"], ids, 3, run)
    # wave 1: N = 3 tries each. "some" gets 1 success (id 31) -> rate 1/3 -> 6 more tries;
    # "never" has rate 0, floored at 1/4 -> 12 wanted, capped at the 9 states left.
    assert run.waves[0] == [(t, i) for t in ("always", "some", "never") for i in (30, 31, 32)]
    assert run.waves[1] == [("some", i) for i in range(33, 39)] + [
        ("never", i) for i in range(33, 42)
    ]
    assert len(run.waves) == 2  # "some" reached 3 (ids 31, 34, 36, 37), "never" is out of tries
    tried = [pair for wave in run.waves for pair in wave]
    assert len(tried) == len(set(tried)) and all(i in ids for _, i in tried)

    assert status == {
        "always": {"tries": 3, "successes": 3, "needed": 3, "reached": True},
        "some": {"tries": 9, "successes": 4, "needed": 3, "reached": True},
        "never": {"tries": 12, "successes": 0, "needed": 3, "reached": False},
    }
    used = {(r["task_id"], r["init_state_id"]) for r in rollouts if r["used"]}
    # the first N successes in init-state order; the 4th success (37) is recorded, not used
    assert used == {("always", 30), ("always", 31), ("always", 32)} | {
        ("some", 31),
        ("some", 34),
        ("some", 36),
    }
    assert len(rollouts) == 3 + 9 + 12


def test_used_successes_do_not_depend_on_wave_sizes() -> None:
    # Whatever the waves, the used set is the first N successes of the id prefix.
    ids = list(range(12))
    run = Recorder()
    rollouts, status = collect_calibration(["some"], ids, 2, run)
    assert [i for _, i in run.waves[0]] == [0, 1]
    assert {r["init_state_id"] for r in rollouts if r["used"]} == {1, 4}
    assert status["some"]["reached"]
    with pytest.raises(ValueError, match="needed"):
        collect_calibration(["some"], ids, 0, run)


def test_a_lost_rollout_is_an_error_not_a_silent_gap() -> None:
    with pytest.raises(RuntimeError, match="no rollout came back"):
        collect_calibration(["some"], range(4), 2, lambda batch: [])


def test_calibration_budget_defaults_to_4n_and_gets_its_own_init_states() -> None:
    cfg = ExperimentConfig.model_validate(
        {
            "name": "t",
            "experiments": ["active", "failure"],
            "target_tasks": ["a/x", "a/y"],
            "arms": [{"name": "random", "strategy": "random"}],
            "pool_size_per_task": 3,
            "evaluation": {"rollouts_per_task": 4},
            "failure": {"calibration_successes": 5, "test_rollouts_per_task": 6},
        }
    )
    assert cfg.failure.calibration_budget == 20
    ranges = cfg.init_ranges(50)
    assert len(ranges["failure_calibration"]) == 20
    assert not set(ranges["failure_calibration"]) & set(ranges["failure_test"])
    assert not set(ranges["failure_calibration"]) & set(ranges["pool"])
    with pytest.raises(ValueError, match="calibration_max_rollouts"):
        ExperimentConfig.model_validate(
            cfg.model_dump()
            | {"failure": {"calibration_successes": 5, "calibration_max_rollouts": 4}}
        )


def test_stac_first_decision_counts_as_zero_in_the_failure_rows():
    """STAC has no score at an episode's first decision: the row holds 0 (what the service's
    alarm window adds for it), never NaN; a missing non-episode score stays NaN."""
    from types import SimpleNamespace

    from uqvla.controller.final_policy import rollout_row

    decisions = [
        SimpleNamespace(vfd=1.0, scores={"vfd": 1.0}),
        SimpleNamespace(vfd=2.0, scores={"vfd": 2.0, "stac": 0.25}),
    ]
    r = SimpleNamespace(
        task_id="t",
        record=SimpleNamespace(init_state_id=3, success=True, steps=20, decisions=decisions),
    )
    row = rollout_row(r, ("vfd", "stac", "gu"))
    assert row["scores"]["vfd"] == [1.0, 2.0]
    assert row["scores"]["stac"] == [0.0, 0.25]
    assert all(v != v for v in row["scores"]["gu"])  # NaN: asked for but never served
