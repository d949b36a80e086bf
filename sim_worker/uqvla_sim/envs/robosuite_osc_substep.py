"""robosuite 1.4's in-between physics substep (OSC arm, one gripper), without its Python overhead.

Of the 25 substeps of a control step, 24 are not policy steps: the controller's goal is fixed,
and `RobotEnv._pre_action` only runs the OSC law and writes the controls. robosuite spends most
of such a substep in Python around the math: name lookups per call, the Jacobian computed four
times (twice for `jacp`, twice for `jacr`), list fancy-indexing, property chains, and the
gripper's control range rebuilt from actuator names. On the 2026-12-24 CPU a control step took
22.9 ms (0.9 ms per substep), while `mj_forward` and `mj_step2`, timed alone, took ~0.16 and
~0.03 ms (`docs/benchmarks.md`, "Physics step", has the modes side by side).

`osc_pre_action` does the same arithmetic in the same order, on arrays of the same shapes and
layouts, and sets the same attributes on the controller, the robot and the gripper, so every
later reader (observables, the next policy step's buffers) sees what robosuite would have left.
What it caches never changes within an episode of these envs: site, joint and actuator indices,
the actuators' control ranges. `tests/sim/test_sim_robosuite_stepping.py` compares full states
with robosuite's own `env.step`, bit for bit.

It applies only to what it re-implements: single-arm robots whose `control`, `grip_action`
and controller methods are robosuite's own, an `OperationalSpaceController` without
interpolators, and an env whose `_pre_action` is `RobotEnv`'s (LIBERO's override only calls it).
`supports_osc_substep` says whether an env qualifies; anything else keeps robosuite's path.
"""

from __future__ import annotations

import functools
import sys
from typing import Any

import mujoco
import numpy as np


class _Arm:
    """One robot's cached indices, read once from robosuite's own names."""

    __slots__ = (
        "sim",
        "robot",
        "controller",
        "gripper",
        "action_dim",
        "control_dim",
        "site_id",
        "qpos_index",
        "qvel_index",
        "torque_low",
        "torque_high",
        "joint_actuators",
        "grip_actuators",
        "grip_bias",
        "grip_weight",
    )

    def __init__(self, env: Any, robot: Any) -> None:
        model = env.sim.model
        controller = robot.controller
        self.sim = env.sim
        self.robot = robot
        self.controller = controller
        self.gripper = robot.gripper
        self.action_dim = robot.action_dim
        self.control_dim = controller.control_dim
        self.site_id = model.site_name2id(controller.eef_name)
        # Index arrays instead of robosuite's lists of numpy ints, which numpy converts on every
        # use: the same elements, the same result layouts.
        self.qpos_index = np.asarray(controller.qpos_index, dtype=np.intp)
        self.qvel_index = np.asarray(controller.qvel_index, dtype=np.intp)
        self.torque_low, self.torque_high = robot.torque_limits
        self.joint_actuators = robot._ref_joint_actuator_indexes
        self.grip_actuators = [model.actuator_name2id(a) for a in self.gripper.actuators]
        ctrl_range = model.actuator_ctrlrange[self.grip_actuators]
        # As Manipulator.grip_action computes them, once instead of every substep.
        self.grip_bias = 0.5 * (ctrl_range[:, 1] + ctrl_range[:, 0])
        self.grip_weight = 0.5 * (ctrl_range[:, 1] - ctrl_range[:, 0])


def supports_osc_substep(env: Any) -> bool:
    """Whether every robot of `env` runs exactly the code `osc_pre_action` re-implements."""
    from robosuite.controllers.base_controller import Controller
    from robosuite.controllers.osc import OperationalSpaceController
    from robosuite.environments.robot_env import RobotEnv
    from robosuite.robots.manipulator import Manipulator
    from robosuite.robots.single_arm import SingleArm

    if _effective_pre_action(type(env)) is not RobotEnv._pre_action:
        return False
    for robot in env.robots:
        controller = getattr(robot, "controller", None)
        if not (
            type(robot).control is SingleArm.control
            and type(robot).grip_action is Manipulator.grip_action
            and robot.has_gripper
            and type(controller) is OperationalSpaceController
            and type(controller).update is Controller.update
            and controller.interpolator_pos is None
            and controller.interpolator_ori is None
        ):
            return False
    return True


def _effective_pre_action(cls: type) -> Any:
    """`cls._pre_action`, with LIBERO's pass-through override read as `RobotEnv._pre_action`."""
    pre_action = getattr(cls, "_pre_action", None)
    bddl = sys.modules.get("libero.libero.envs.bddl_base_domain")
    if bddl is not None and pre_action is bddl.BDDLBaseDomain._pre_action:
        from robosuite.environments.robot_env import RobotEnv

        return RobotEnv._pre_action
    return pre_action


def arms_of(env: Any, cached: list[_Arm] | None) -> list[_Arm]:
    """`cached` while it still describes `env`, else fresh: robosuite's `Robot.reset` loads a new
    controller on every reset, and a hard reset builds a new sim."""
    if (
        cached is not None
        and len(cached) == len(env.robots)
        and all(
            a.sim is env.sim
            and a.robot is r
            and a.controller is r.controller
            and a.gripper is r.gripper
            for a, r in zip(cached, env.robots, strict=True)
        )
    ):
        return cached
    return [_Arm(env, robot) for robot in env.robots]


def osc_pre_action(env: Any, arms: list[_Arm], action: np.ndarray) -> None:
    """`env._pre_action(action, policy_step=False)` for envs `supports_osc_substep` accepts."""
    if len(action) != env.action_dim:
        raise AssertionError(
            f"environment got invalid action dimension -- expected {env.action_dim}, got {len(action)}"
        )
    model, data = env.sim.model._model, env.sim.data._data
    cutoff = 0
    for arm in arms:
        robot_action = action[cutoff : cutoff + arm.action_dim]
        cutoff += arm.action_dim
        torques = _run_osc(arm, model, data)
        # SingleArm.control, policy_step=False: clip, grip, write the controls.
        robot = arm.robot
        robot.torques = np.clip(torques, arm.torque_low, arm.torque_high)
        gripper_action = robot_action[arm.control_dim :]
        gripper_action_actual = arm.gripper.format_action(gripper_action)
        data.ctrl[arm.grip_actuators] = arm.grip_bias + arm.grip_weight * gripper_action_actual
        data.ctrl[arm.joint_actuators] = robot.torques


@functools.cache
def _osc_math() -> tuple[Any, Any, Any]:
    """robosuite's numba-jitted OSC functions, imported once (robosuite is imported lazily, and an
    import statement in `_run_osc` would run on every substep)."""
    from robosuite.utils.control_utils import nullspace_torques, opspace_matrices, orientation_error

    return nullspace_torques, opspace_matrices, orientation_error


def _run_osc(arm: _Arm, model: Any, data: Any) -> np.ndarray:
    """`OperationalSpaceController.run_controller` without interpolators, term for term."""
    nullspace_torques, opspace_matrices, orientation_error = _osc_math()
    c = arm.controller
    if c.new_update:
        _update_state(arm, model, data)
    desired_pos = np.array(c.goal_pos)
    desired_ori = np.array(c.goal_ori)
    ori_error = orientation_error(desired_ori, c.ee_ori_mat)
    position_error = desired_pos - c.ee_pos
    vel_pos_error = -c.ee_pos_vel
    desired_force = np.multiply(np.array(position_error), np.array(c.kp[0:3])) + np.multiply(
        vel_pos_error, c.kd[0:3]
    )
    vel_ori_error = -c.ee_ori_vel
    desired_torque = np.multiply(np.array(ori_error), np.array(c.kp[3:6])) + np.multiply(
        vel_ori_error, c.kd[3:6]
    )
    lambda_full, lambda_pos, lambda_ori, nullspace_matrix = opspace_matrices(
        c.mass_matrix, c.J_full, c.J_pos, c.J_ori
    )
    if c.uncoupling:
        decoupled_force = np.dot(lambda_pos, desired_force)
        decoupled_torque = np.dot(lambda_ori, desired_torque)
        decoupled_wrench = np.concatenate([decoupled_force, decoupled_torque])
    else:
        desired_wrench = np.concatenate([desired_force, desired_torque])
        decoupled_wrench = np.dot(lambda_full, desired_wrench)
    c.torques = np.dot(c.J_full.T, decoupled_wrench) + data.qfrc_bias[arm.qvel_index]
    c.torques += nullspace_torques(
        c.mass_matrix, nullspace_matrix, c.initial_joint, c.joint_pos, c.joint_vel
    )
    c.new_update = True  # Controller.run_controller: the next substep reads the state again
    return c.torques


def _update_state(arm: _Arm, model: Any, data: Any) -> None:
    """`Controller.update()`: the end effector's state, Jacobians and mass matrix.

    robosuite runs a full `mj_forward` here; `mj_step1` (positions and velocities) computes every
    quantity read below and in `_run_osc` (site poses, Jacobians, `qM`, `qfrc_bias`), and skips
    the actuation, acceleration and constraint stages, which `mj_step2` computes again with the
    new controls anyway. `mj_step1` + controls + `mj_step2` is MuJoCo's documented split of
    `mj_step`. Only in-between substeps come here: a policy step's robot buffers read the force
    sensor, an acceleration-stage quantity, so it keeps robosuite's forward.
    """
    c = arm.controller
    mujoco.mj_step1(model, data)
    sid, nv = arm.site_id, model.nv
    c.ee_pos = np.array(data.site_xpos[sid])
    c.ee_ori_mat = np.array(data.site_xmat[sid].reshape([3, 3]))
    # One mj_jacSite for both halves; robosuite calls it once per half and again per velocity.
    jacp = np.zeros((3, nv))
    jacr = np.zeros((3, nv))
    mujoco.mj_jacSite(model, data, jacp, jacr, sid)
    qvel = data.qvel
    c.ee_pos_vel = np.array(np.dot(jacp, qvel))
    c.ee_ori_vel = np.array(np.dot(jacr, qvel))
    c.joint_pos = np.array(data.qpos[arm.qpos_index])
    c.joint_vel = np.array(qvel[arm.qvel_index])
    c.J_pos = np.array(jacp.reshape((3, -1))[:, arm.qvel_index])
    c.J_ori = np.array(jacr.reshape((3, -1))[:, arm.qvel_index])
    c.J_full = np.array(np.vstack([c.J_pos, c.J_ori]))
    mass_matrix = np.ndarray(shape=(nv, nv), dtype=np.float64, order="C")
    mujoco.mj_fullM(model, mass_matrix, data.qM)
    mass_matrix = np.reshape(mass_matrix, (len(qvel), len(qvel)))
    c.mass_matrix = mass_matrix[arm.qvel_index, :][:, arm.qvel_index]
    c.new_update = False
