"""The one list of estimator / strategy / noise-mode names, and the places that must follow it."""

from __future__ import annotations

from typing import get_args

import pytest
from pydantic import ValidationError

from uqvla.acquisition import STRATEGIES as SELECTION_STRATEGIES
from uqvla.controller.config import REPORT_ESTIMATORS, ArmConfig, ExperimentConfig
from uqvla.names import (
    EPISODE_ESTIMATORS,
    ESTIMATORS,
    NOISE_MODES,
    PREFIX_ESTIMATORS,
    SAMPLED_ESTIMATORS,
    STRATEGIES,
    Estimator,
)
from uqvla.scoring.noise import STREAMS


def test_every_estimator_has_its_own_noise_stream_and_vfd_is_stream_0() -> None:
    # Entropy / Perplexity are read off the VLM prefix pass, STAC compares the VFD pass's
    # samples across an episode's decisions, RND-OE reads member 0's encoding: no noise
    assert set(STREAMS) == set(SAMPLED_ESTIMATORS)
    assert set(SAMPLED_ESTIMATORS) == set(ESTIMATORS) - {
        *PREFIX_ESTIMATORS,
        *EPISODE_ESTIMATORS,
        "rnd_oe",
    }
    assert len(set(STREAMS.values())) == len(STREAMS) and STREAMS["vfd"] == 0


def test_the_tuples_are_the_literal_types() -> None:
    assert (
        ESTIMATORS
        == get_args(Estimator)
        == (
            "vfd",
            "action_l2",
            "ace",
            "decu",
            "gu",
            "entropy",
            "perplexity",
            "stac",
            "rnd_oe",
        )
    )
    assert PREFIX_ESTIMATORS == ("entropy", "perplexity")
    assert NOISE_MODES == ("two_way", "one_way", "shared")
    assert SELECTION_STRATEGIES is STRATEGIES
    assert sorted(REPORT_ESTIMATORS) == sorted(ESTIMATORS)


def test_the_controller_config_refuses_names_outside_the_list() -> None:
    assert ArmConfig(name="a", strategy="diversity", estimator="decu").estimator == "decu"
    with pytest.raises(ValidationError, match="estimator"):
        ArmConfig(name="a", estimator="nope")
    # a known name default-policy members cannot score: named with the reason (an arm alone
    # takes it: SmolVLA members, policy.kind smolvla, have the VLM prefix it reads)
    assert ArmConfig(name="a", estimator="entropy").estimator == "entropy"
    arms = [{"name": "a", "estimator": "entropy"}]
    with pytest.raises(ValidationError, match="arms.0.estimator: 'entropy' needs members with a"):
        ExperimentConfig.model_validate({"name": "t", "target_tasks": ["a/x", "a/y"], "arms": arms})
    with pytest.raises(ValidationError, match="strategy"):
        ArmConfig(name="a", strategy="greedy")


def test_episode_estimators_are_refused_where_a_candidate_is_scored() -> None:
    from uqvla.controller.config import POOL_ESTIMATORS

    assert "stac" in REPORT_ESTIMATORS and "stac" not in POOL_ESTIMATORS
    with pytest.raises(ValidationError, match="estimator"):
        ArmConfig(name="a", estimator="stac")
