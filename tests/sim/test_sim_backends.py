"""Plain robosuite envs and LIBERO through the same SimEnv interface."""

import numpy as np
import pytest

from uqvla_sim.env_api import CAMERAS, FEATURE_DIM, STATE_DIM, SimEnv
from uqvla_sim.envs import make_env
from uqvla_sim.envs.libero_backend import LiberoAssetsMissing, find_assets


@pytest.mark.sim
@pytest.mark.slow
@pytest.mark.parametrize("name", ["Lift", "Stack", "PickPlaceCan"])
def test_robosuite_env_reset_observe_and_expert(name):
    env = make_env(f"robosuite/{name}", render=True)
    try:
        assert isinstance(env, SimEnv)
        env.reset(2)
        a = env.observe(render=True)
        assert not env.success()
        assert set(a.images) == set(CAMERAS) and a.images["agentview"].shape == (128, 128, 3)
        assert a.state.shape == (STATE_DIM,) and a.features.shape == (FEATURE_DIM,)
        env.step(np.full(7, 0.4))
        env.reset(2)
        b = env.observe(render=True)
        np.testing.assert_array_equal(a.state, b.state)
        np.testing.assert_array_equal(a.images["wrist"], b.images["wrist"])
        env.reset(0, expert_seed=0)
        solved = any(env.step(env.expert_action()).success for _ in range(env.task.max_steps))
        assert solved, f"robosuite/{name}: expert failed"
    finally:
        env.close()


def _assets_missing_reason() -> str | None:
    try:
        find_assets()
    except LiberoAssetsMissing as e:
        return str(e).splitlines()[0]
    return None


def test_libero_without_assets_raises_a_clear_error():
    if _assets_missing_reason() is None:
        pytest.skip("LIBERO assets are installed here")
    with pytest.raises(LiberoAssetsMissing, match="LIBERO assets") as info:
        make_env("libero_10/0")
    assert "UQVLA_LIBERO_ASSETS" in str(info.value) and "docs/experts.md" in str(info.value)


@pytest.mark.libero
@pytest.mark.sim
def test_libero_env_reset_and_observe():
    reason = _assets_missing_reason()
    if reason is not None:
        pytest.skip(reason)
    env = make_env("libero_10/0", render=True)
    try:
        env.reset(0)
        a = env.observe(render=True)
        assert a.images["agentview"].shape == (128, 128, 3) and a.state.shape == (STATE_DIM,)
        env.step(np.zeros(7))
        env.reset(0)
        np.testing.assert_array_equal(a.state, env.observe(render=False).state)
        assert not env.success()
    finally:
        env.close()
