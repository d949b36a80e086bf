"""The one-forward control step equals robosuite's `MujocoEnv.step` bit for bit.

Each case resets an env to a stored initial state, runs the task's expert through robosuite's
own `env.step` and records the actions, then resets to the same state and replays the actions
through `step_control`. After every control step the full physics state, the derived
quantities the controller and the observations read, robosuite's observables and the
success flag must be equal, not close.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from uqvla_sim.envs import make_env
from uqvla_sim.envs.robosuite_stepping import _supports_fast_step, physics_step_mode, step_control

pytestmark = pytest.mark.sim

DERIVED = (
    "qpos",
    "qvel",
    "act",
    "qacc",
    "qacc_warmstart",
    "xpos",
    "xquat",
    "site_xpos",
    "qfrc_bias",
    "actuator_force",
    "sensordata",
    "ctrl",
)


RECENT_BUFFERS = (
    "recent_qpos",
    "recent_actions",
    "recent_torques",
    "recent_ee_forcetorques",
    "recent_ee_pose",
    "recent_ee_vel",
    "recent_ee_vel_buffer",
    "recent_ee_acc",
)


def _snapshot(sim_env) -> dict[str, np.ndarray]:
    env = sim_env.env if hasattr(sim_env, "env") else sim_env
    data = env.sim.data._data
    snap = {k: np.array(getattr(data, k)) for k in DERIVED}
    snap["time"] = np.array(data.time)
    for name, obs in env._observables.items():
        if obs.is_enabled() and obs.is_active() and obs.modality != "image":
            snap[f"obs:{name}"] = np.array(obs.obs)
    for i, robot in enumerate(env.robots):
        # What the controller, the robot and the gripper leave behind for later readers.
        controller = robot.controller
        for attr in (
            "ee_pos",
            "ee_ori_mat",
            "ee_pos_vel",
            "ee_ori_vel",
            "joint_pos",
            "joint_vel",
            "J_full",
            "mass_matrix",
            "torques",
        ):
            snap[f"robot{i}:controller.{attr}"] = np.array(getattr(controller, attr))
        for attr in ("goal_pos", "goal_ori"):
            snap[f"robot{i}:controller.{attr}"] = np.array(getattr(controller, attr))
        snap[f"robot{i}:torques"] = np.array(robot.torques)
        for buffer in RECENT_BUFFERS:  # the policy step's bookkeeping
            held = getattr(
                robot, buffer
            )  # a RingBuffer (buf, ptr) or a DeltaBuffer (last, current)
            for part in ("buf", "ptr", "last", "current"):
                if hasattr(held, part):
                    snap[f"robot{i}:{buffer}.{part}"] = np.array(getattr(held, part))
        snap[f"robot{i}:gripper.current_action"] = np.array(robot.gripper.current_action)
    snap["proprio"] = sim_env.proprio_state()
    snap["features"] = sim_env.features()
    snap["success"] = np.array(sim_env.success())
    return snap


def _expert_run(
    sim_env, init_state_id: int, steps: int, *, fast: bool, actions: list[np.ndarray] | None = None
):
    sim_env.reset(init_state_id)
    robosuite_env = sim_env.env
    recorded, snaps = [], []
    for t in range(steps):
        a = sim_env.expert_action() if actions is None else actions[t]
        a = np.clip(np.asarray(a, dtype=np.float64), -1.0, 1.0)
        if fast:
            step_control(robosuite_env, a)
        else:
            robosuite_env.step(a)
        sim_env._steps += 1
        recorded.append(a)
        snaps.append(_snapshot(sim_env))
    return recorded, snaps


def _assert_same(reference, fast) -> None:
    assert len(reference) == len(fast)
    for t, (a, b) in enumerate(zip(reference, fast, strict=True)):
        for key in a:
            assert np.array_equal(a[key], b[key]), f"step {t}: {key} differs"


@pytest.mark.parametrize(
    ("task_id", "steps"),
    [("tabletop/lift_can", 60), ("tabletop/stack_blue_on_red", 90), ("robosuite/PickPlaceCan", 40)],
)
def test_fast_control_step_equals_robosuite_step(task_id, steps):
    env = make_env(task_id, camera_size=64, render=False)
    try:
        assert _supports_fast_step(env.env), "the fast path must be taken for this env"
        actions, reference = _expert_run(env, 1, steps, fast=False)
        _, fast = _expert_run(env, 1, steps, fast=True, actions=actions)
        _assert_same(reference, fast)
        assert env.env._uqvla_osc, "the OSC substep must be taken for this env"
        assert all(arm.fused for arm in env.env._uqvla_osc_arms), (
            "the fused kernel must have matched numpy's path here (robosuite_osc_fused)"
        )
        # Again after a reset, which loads a new controller: the cached indices follow it.
        _, again = _expert_run(env, 1, steps, fast=True, actions=actions)
        _assert_same(reference, again)
        # The episode really moved the scene (the check is not of a robot at rest).
        assert not np.array_equal(reference[0]["features"], reference[-1]["features"])
    finally:
        env.close()


@pytest.mark.parametrize("task_id", ["tabletop/lift_can", "robosuite/PickPlaceCan"])
def test_an_env_without_a_gl_context_steps_like_one_with_it(task_id):
    """render=False builds no offscreen context (most of a build's time); the expert, the
    stored initial state and every control step must come out the same as with one."""
    with_gl = make_env(task_id, camera_size=64, render=True)
    without = make_env(task_id, camera_size=64, render=False)
    try:
        assert with_gl.env.sim._render_context_offscreen is not None
        assert without.env.sim._render_context_offscreen is None
        actions, reference = _expert_run(with_gl, 2, 50, fast=True)
        again, stepped = _expert_run(without, 2, 50, fast=True)
        assert all(np.array_equal(a, b) for a, b in zip(actions, again, strict=True))
        _assert_same(reference, stepped)
        assert with_gl.observe(render=True).images  # the rendering env still renders
    finally:
        with_gl.close()
        without.close()


def test_an_rk4_model_takes_robosuites_own_step():
    env = make_env("tabletop/lift_can", camera_size=64, render=False)
    try:
        env.env.sim.model._model.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
        env.env._uqvla_fast_step = None  # decide again for the changed model
        assert not _supports_fast_step(env.env)
        actions, reference = _expert_run(env, 2, 15, fast=False)
        _, through_fallback = _expert_run(env, 2, 15, fast=True, actions=actions)
        _assert_same(reference, through_fallback)
        assert env.env._uqvla_fast_step is False
    finally:
        env.close()


@pytest.mark.libero
def test_fast_control_step_equals_robosuite_step_on_libero(libero_assets):
    env = make_env("libero_object/0", camera_size=64, render=False)
    try:
        assert _supports_fast_step(env.env)
        actions, reference = _expert_run(env, 0, 40, fast=False)
        _, fast = _expert_run(env, 0, 40, fast=True, actions=actions)
        _assert_same(reference, fast)
        assert env.env._uqvla_osc, "LIBERO's pass-through _pre_action takes the OSC substep"
    finally:
        env.close()


@pytest.mark.parametrize("mode", ["robosuite", "one-forward", "osc-numpy"])
def test_every_physics_step_mode_gives_robosuites_states(monkeypatch, mode):
    env = make_env("tabletop/lift_can", camera_size=64, render=False)
    try:
        actions, reference = _expert_run(env, 3, 15, fast=False)
        monkeypatch.setenv("UQVLA_PHYSICS_STEP", mode)
        env.env._uqvla_fast_step = None  # decide again under this mode
        _, stepped = _expert_run(env, 3, 15, fast=True, actions=actions)
        _assert_same(reference, stepped)
        assert env.env._uqvla_fast_step is (mode != "robosuite")
        assert env.env._uqvla_osc is (mode == "osc-numpy")
        if mode == "osc-numpy":  # the OSC substep's numpy path, never the kernel
            assert not any(arm.fused for arm in env.env._uqvla_osc_arms)
    finally:
        env.close()


def test_an_unknown_physics_step_mode_is_named(monkeypatch):
    monkeypatch.setenv("UQVLA_PHYSICS_STEP", "fastest")
    with pytest.raises(
        ValueError, match=r"UQVLA_PHYSICS_STEP='fastest': expected one of robosuite"
    ):
        physics_step_mode()


def test_a_fused_kernel_that_differs_from_numpy_is_not_used(monkeypatch):
    """The first substep of every arm runs numpy's path and the kernel side by side; one output
    one ulp off and the arm keeps numpy's path, with robosuite's states all the same."""
    from uqvla_sim.envs import robosuite_osc_fused

    kernel = robosuite_osc_fused.fused_substep()
    assert kernel is not None

    def one_ulp_off(*args):
        out = list(kernel(*args))
        out[11] = np.nextafter(out[11], np.inf)  # the robot's clipped torques
        return tuple(out)

    monkeypatch.setattr(robosuite_osc_fused, "fused_substep", lambda: one_ulp_off)
    env = make_env("tabletop/lift_can", camera_size=64, render=False)
    try:
        actions, reference = _expert_run(env, 1, 30, fast=False)
        _, fast = _expert_run(env, 1, 30, fast=True, actions=actions)
        _assert_same(reference, fast)
        arms = env.env._uqvla_osc_arms
        assert env.env._uqvla_osc and arms and not any(arm.fused for arm in arms)
    finally:
        env.close()
