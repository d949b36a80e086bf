"""The tabletop suite on real robosuite envs: stored init states, observation format,
success predicates, scripted experts. One mujoco scene is shared by all tasks (set_task)."""

import numpy as np
import pytest

from uqvla_sim.env_api import ACTION_DIM, CAMERAS, FEATURE_DIM, STATE_DIM, SimEnv
from uqvla_sim.envs import list_tasks, make_env
from uqvla_sim.envs.tabletop.tasks import BY_ID

pytestmark = pytest.mark.sim

TARGET = [t.task_id for t in list_tasks("tabletop", "target")]
PRETRAIN = [t.task_id for t in list_tasks("tabletop", "pretrain")]


@pytest.fixture(scope="module")
def env():
    e = make_env(TARGET[0], camera_size=128, render=True)
    yield e
    e.close()


def use(env, task_id):
    env.set_task(BY_ID[task_id])
    return env


def run_expert(env, init_state_id, seed):
    env.reset(init_state_id, expert_seed=seed)
    for t in range(env.task.max_steps):
        if env.step(env.expert_action()).success:
            return True, t + 1
    return False, env.task.max_steps


def test_env_implements_protocol(env):
    assert isinstance(env, SimEnv)


@pytest.mark.parametrize("task_id", TARGET + PRETRAIN)
def test_reset_restores_stored_state_exactly(env, task_id):
    use(env, task_id)
    assert len(env.init_states) >= 50
    for i in (0, 23, 49):
        env.reset(i)
        first = env.observe(render=False)
        for _ in range(5):
            env.step(np.array([0.5, -0.5, 0.3, 0.0, 0.0, 0.2, 1.0]))
        moved = env.observe(render=False)
        assert not np.array_equal(first.state, moved.state)
        env.reset(i)
        again = env.observe(render=False)
        np.testing.assert_array_equal(first.state, again.state)
        np.testing.assert_array_equal(first.features, again.features)
        assert again.step == 0
    env.reset(0)
    other = env.observe(render=False)
    env.reset(1)
    assert not np.array_equal(other.features, env.observe(render=False).features)


@pytest.mark.parametrize("task_id", TARGET + PRETRAIN)
def test_success_predicate_false_at_every_initial_state(env, task_id):
    use(env, task_id)
    for i in range(len(env.init_states)):
        env.reset(i)
        assert not env.success(), f"{task_id} already solved at init state {i}"


def test_same_state_gives_identical_images(env):
    use(env, TARGET[0])
    env.reset(7)
    a = env.observe(render=True)
    env.step(np.ones(ACTION_DIM) * 0.5)
    env.reset(7)
    b = env.observe(render=True)
    for cam in CAMERAS:
        np.testing.assert_array_equal(a.images[cam], b.images[cam])


def test_observation_format(env):
    use(env, "tabletop/stack_red_on_green")
    env.reset(3)
    obs = env.observe(render=True)
    assert set(obs.images) == set(CAMERAS)
    for cam in CAMERAS:
        img = obs.images[cam]
        assert img.shape == (128, 128, 3) and img.dtype == np.uint8
        assert img.std() > 5  # a real rendering, not a blank frame
    assert obs.state.shape == (STATE_DIM,) and obs.state.dtype == np.float32
    assert obs.features.shape == (FEATURE_DIM,) and obs.features.dtype == np.float32
    assert obs.instruction == env.task.instruction and obs.task_id == env.task.task_id
    # Images are OpenGL's bottom-up buffer flipped once, so they are upright.
    raw = env.env.sim.render(camera_name="agentview", width=128, height=128)
    np.testing.assert_array_equal(obs.images["agentview"], raw[::-1])
    # Features: object pose (the red cube) then target pose (the green cube).
    np.testing.assert_allclose(obs.features[:3], env.pos("red_cube"), atol=1e-6)
    np.testing.assert_allclose(obs.features[7:10], env.pos("green_cube"), atol=1e-6)
    # No rendering unless asked for.
    assert env.observe(render=False).images == {}


def test_state_is_eef_pose_and_gripper(env):
    use(env, TARGET[0])
    env.reset(0)
    s = env.observe(render=False).state
    np.testing.assert_allclose(s[:3], env.robot_view().eef_pos, atol=1e-6)
    assert (
        abs(np.linalg.norm(s[3:6]) - np.pi) < 0.3
    )  # the hand points down: ~pi about a horizontal axis
    assert s[6] > 0.03 and s[7] < -0.03  # open Panda fingers at +/- 0.04


def test_bad_action_and_state_id_name_the_field(env):
    use(env, TARGET[0])
    env.reset(0)
    with pytest.raises(ValueError, match="action"):
        env.step(np.zeros(6))
    with pytest.raises(ValueError, match="action"):
        env.step(np.full(7, np.nan))
    with pytest.raises(ValueError, match="init_state_id"):
        env.reset(50)


def test_expert_rollouts_are_reproducible_and_seed_dependent(env):
    use(env, "tabletop/red_cube_in_bin")

    def actions(seed):
        env.reset(4, expert_seed=seed)
        out = []
        for _ in range(25):
            a = env.expert_action()
            env.step(a)
            out.append(a)
        return np.array(out), env.observe(render=False).state

    a1, s1 = actions(11)
    a2, s2 = actions(11)
    a3, _ = actions(12)
    np.testing.assert_array_equal(a1, a2)
    np.testing.assert_array_equal(s1, s2)
    assert np.abs(a1 - a3).max() > 0.05  # a different expert seed gives a different demo


@pytest.mark.slow
@pytest.mark.parametrize("task_id", TARGET)
def test_expert_solves_target_task(env, task_id):
    use(env, task_id)
    for init_id, seed in ((0, 0), (31, 1)):
        ok, steps = run_expert(env, init_id, seed)
        assert ok, f"{task_id}: expert failed from init state {init_id} (seed {seed})"
        assert not env.success() or steps > 1


@pytest.mark.parametrize("task_id", PRETRAIN)
def test_expert_solves_pretrain_task(env, task_id):
    use(env, task_id)
    ok, _ = run_expert(env, 5, 3)
    assert ok, f"{task_id}: expert failed"


def test_init_state_regenerates_from_its_seed(env):
    use(env, "tabletop/can_on_plate")
    stored = env.init_states
    state, grip = env.generate_init_state(9)
    np.testing.assert_allclose(state, stored.states[9], atol=1e-9)
    np.testing.assert_allclose(grip, stored.gripper_actions[9])


def test_camera_size_256_and_render_off():
    e = make_env("tabletop/lift_can", camera_size=256, render=True)
    try:
        e.reset(0)
        assert e.observe().images["wrist"].shape == (256, 256, 3)
    finally:
        e.close()
    with pytest.raises(ValueError, match="camera_size"):
        make_env("tabletop/lift_can", camera_size=100)
