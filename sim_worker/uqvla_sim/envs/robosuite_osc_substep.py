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

With a Panda gripper, the arithmetic runs as one compiled call (`robosuite_osc_fused`): the
first in-between substep of each arm runs numpy's path and the kernel side by side, and from
then on the arm's in-between substeps and policy steps (`osc_policy_step`) take the kernel if
the two agreed bit for bit, numpy's path otherwise.
"""

from __future__ import annotations

import functools
import sys
from typing import Any

import mujoco
import numpy as np

from uqvla_sim.envs.robosuite_osc_fused import (
    apply_outputs,
    apply_state,
    fused_matches,
    fused_substep,
    push_recent,
    read_state,
    run_kernel,
)

try:  # np.clip's own ufunc, without np.clip's two Python wrappers around it: the same values
    from numpy._core.umath import clip as _clip
except ImportError:  # a numpy that moved it
    _clip = np.clip


class _Arm:
    """One robot's cached indices and buffers, read once from robosuite's own names."""

    __slots__ = (
        "sim",
        "robot",
        "controller",
        "gripper",
        "panda_gripper",
        "action_dim",
        "control_dim",
        "site_id",
        "qpos_index",
        "qvel_index",
        "qvel_columns",
        "torque_low",
        "torque_high",
        "joint_actuators",
        "grip_actuators",
        "grip_bias",
        "grip_weight",
        "jacp",
        "jacr",
        "full_mass",
        "qpos_indices",
        "grip_actuator_indices",
        "joint_actuator_indices",
        "grip_low",
        "grip_high",
        "fused_allowed",
        "fused",
    )

    def __init__(self, env: Any, robot: Any, fused: bool = True) -> None:
        from robosuite.models.grippers.panda_gripper import PandaGripper

        model = env.sim.model
        controller = robot.controller
        self.sim = env.sim
        self.robot = robot
        self.controller = controller
        self.gripper = robot.gripper
        # PandaGripper.format_action's arithmetic is inlined per substep (`_Step.grip`).
        self.panda_gripper = type(self.gripper).format_action is PandaGripper.format_action
        self.action_dim = robot.action_dim
        self.control_dim = controller.control_dim
        self.site_id = model.site_name2id(controller.eef_name)
        # For vectors, slices where the indices are a contiguous run (the arm's joints are), index
        # arrays otherwise, instead of robosuite's lists of numpy ints, which numpy converts on
        # every use. Both select the same elements.
        self.qpos_index = _index(controller.qpos_index)
        self.qvel_index = _index(controller.qvel_index)
        self.qvel_columns = np.asarray(controller.qvel_index, dtype=np.intp)
        self.torque_low, self.torque_high = robot.torque_limits
        self.joint_actuators = _index(robot._ref_joint_actuator_indexes)
        grip_actuators = [model.actuator_name2id(a) for a in self.gripper.actuators]
        self.grip_actuators = _index(grip_actuators)
        ctrl_range = model.actuator_ctrlrange[grip_actuators]
        # As Manipulator.grip_action computes them, once instead of every substep.
        self.grip_bias = 0.5 * (ctrl_range[:, 1] + ctrl_range[:, 0])
        self.grip_weight = 0.5 * (ctrl_range[:, 1] - ctrl_range[:, 0])
        # mj_jacSite and mj_fullM clear and fill their whole output, so one buffer per arm
        # serves every substep (robosuite allocates new ones each time).
        nv = model.nv
        self.jacp = np.zeros((3, nv))
        self.jacr = np.zeros((3, nv))
        self.full_mass = np.zeros((nv, nv))
        # For the fused kernel (robosuite_osc_fused): every index as an intp array, the
        # gripper's clip bounds as arrays. `fused`: None until the first substep has compared
        # the kernel with numpy's path for this arm, then whether it gave the same bits.
        self.qpos_indices = np.asarray(controller.qpos_index, dtype=np.intp).reshape(-1)
        self.grip_actuator_indices = np.asarray(grip_actuators, dtype=np.intp)
        self.joint_actuator_indices = np.asarray(
            robot._ref_joint_actuator_indexes, dtype=np.intp
        ).reshape(-1)
        dof = len(self.grip_actuator_indices)
        self.grip_low, self.grip_high = np.full(dof, -1.0), np.full(dof, 1.0)
        self.fused_allowed = fused
        usable = fused and self.panda_gripper and fused_substep() is not None
        self.fused = None if usable else False


class _Step:
    """What stays fixed for one arm over a control step's in-between substeps: the controller's
    goal and gains (set only at the policy step; no interpolators) and the gripper's action."""

    __slots__ = ("desired_pos", "desired_ori", "kp_pos", "kd_pos", "kp_ori", "kd_ori", "grip")

    def __init__(self, arm: _Arm, robot_action: np.ndarray) -> None:
        c = arm.controller
        self.desired_pos = np.array(c.goal_pos)
        self.desired_ori = np.array(c.goal_ori)
        self.kp_pos, self.kd_pos = np.array(c.kp[0:3]), c.kd[0:3]
        self.kp_ori, self.kd_ori = np.array(c.kp[3:6]), c.kd[3:6]
        grip = robot_action[arm.control_dim :]
        if arm.panda_gripper:
            if len(grip) != arm.gripper.dof:
                raise AssertionError(f"gripper action: expected {arm.gripper.dof}, got {len(grip)}")
            # PandaGripper.format_action adds `[-1, 1] * speed * sign(action)` each substep.
            grip = np.array([-1.0, 1.0]) * arm.gripper.speed * np.sign(grip)
        self.grip = grip


def _index(indices: Any) -> slice | np.ndarray:
    """`indices` as a slice when they are consecutive and ascending, else as an index array."""
    arr = np.asarray(indices, dtype=np.intp).reshape(-1)
    if len(arr) and np.array_equal(arr, np.arange(arr[0], arr[0] + len(arr))):
        return slice(int(arr[0]), int(arr[0]) + len(arr))
    return arr


def _take(values: np.ndarray, index: slice | np.ndarray) -> np.ndarray:
    """`values[index]` as a new array (a slice alone would be a view into MuJoCo's live data)."""
    return values[index].copy() if isinstance(index, slice) else values[index]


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


def arms_of(env: Any, cached: list[_Arm] | None, fused: bool = True) -> list[_Arm]:
    """`cached` while it still describes `env`, else fresh: robosuite's `Robot.reset` loads a new
    controller on every reset, and a hard reset builds a new sim. `fused` False keeps the arms
    on the numpy path (a benchmark's `osc-numpy` mode)."""
    if (
        cached is not None
        and len(cached) == len(env.robots)
        and all(
            a.sim is env.sim
            and a.robot is r
            and a.controller is r.controller
            and a.gripper is r.gripper
            and a.fused_allowed == fused
            for a, r in zip(cached, env.robots, strict=True)
        )
    ):
        return cached
    return [_Arm(env, robot, fused) for robot in env.robots]


def _check_action_dim(env: Any, action: np.ndarray) -> None:
    """RobotEnv._pre_action's check, with its message."""
    if len(action) != env.action_dim:
        raise AssertionError(
            f"environment got invalid action dimension -- expected {env.action_dim}, got {len(action)}"
        )


def _jacobians_and_mass(arm: _Arm, model: Any, data: Any) -> None:
    """Fill the arm's Jacobian and mass-matrix buffers from MuJoCo's current state."""
    mujoco.mj_jacSite(model, data, arm.jacp, arm.jacr, arm.site_id)
    mujoco.mj_fullM(model, arm.full_mass, data.qM)


def osc_plan(env: Any, arms: list[_Arm], action: np.ndarray) -> list[_Step]:
    """Per arm, what the in-between substeps of this control step share (after its policy step)."""
    _check_action_dim(env, action)
    plan, cutoff = [], 0
    for arm in arms:
        plan.append(_Step(arm, action[cutoff : cutoff + arm.action_dim]))
        cutoff += arm.action_dim
    return plan


def osc_pre_action(env: Any, arms: list[_Arm], plan: list[_Step]) -> None:
    """`env._pre_action(action, policy_step=False)` for envs `supports_osc_substep` accepts;
    `plan` is `osc_plan(env, arms, action)` of this control step."""
    model, data = env.sim.model._model, env.sim.data._data
    for arm, step in zip(arms, plan, strict=True):
        if arm.fused and arm.controller.new_update:
            mujoco.mj_step1(model, data)
            _jacobians_and_mass(arm, model, data)
            apply_outputs(arm, run_kernel(arm, step, data, arm.gripper.current_action, data.ctrl))
            continue
        checking = arm.fused is None and arm.controller.new_update
        action_before = np.array(arm.gripper.current_action) if checking else None
        torques = _run_osc(arm, step, model, data)
        # SingleArm.control, policy_step=False: clip, grip, write the controls.
        robot = arm.robot
        robot.torques = _clip(torques, arm.torque_low, arm.torque_high)
        gripper = arm.gripper
        if arm.panda_gripper:
            gripper.current_action = _clip(gripper.current_action + step.grip, -1.0, 1.0)
            gripper_action_actual = gripper.current_action
        else:
            gripper_action_actual = gripper.format_action(step.grip)
        data.ctrl[arm.grip_actuators] = arm.grip_bias + arm.grip_weight * gripper_action_actual
        data.ctrl[arm.joint_actuators] = robot.torques
        if checking:
            arm.fused = fused_matches(arm, step, data, action_before)


def osc_policy_step(env: Any, arms: list[_Arm], action: np.ndarray) -> list[_Step] | None:
    """`env._pre_action(action, policy_step=True)` through the fused kernel, returning this
    control step's plan; None (nothing done) unless every arm's kernel matched numpy's path and
    every controller is due for its update.

    robosuite's `SingleArm.control` at a policy step: the controller's `update()` (a forward,
    which the force sensors of the bookkeeping below need), `set_goal` (robosuite's own, which
    then skips its update), the OSC law, the clips, the controls, then the robot's buffers of
    recent values. The kernel reads the state again from the same MuJoCo data, so it sees what
    `set_goal` saw.
    """
    if not all(arm.fused and arm.controller.new_update for arm in arms):
        return None
    _check_action_dim(env, action)
    model, data = env.sim.model._model, env.sim.data._data
    plan, cutoff = [], 0
    for arm in arms:
        c = arm.controller
        robot_action = action[cutoff : cutoff + arm.action_dim]
        cutoff += arm.action_dim
        mujoco.mj_forward(model, data)
        _jacobians_and_mass(arm, model, data)
        apply_state(arm, read_state(arm, data))
        c.set_goal(robot_action[: arm.control_dim])
        step = _Step(arm, robot_action)
        apply_outputs(arm, run_kernel(arm, step, data, arm.gripper.current_action, data.ctrl))
        push_recent(arm.robot, robot_action)
        plan.append(step)
    return plan


@functools.cache
def _osc_math() -> tuple[Any, Any, Any]:
    """robosuite's numba-jitted OSC functions, imported once (robosuite is imported lazily, and an
    import statement in `_run_osc` would run on every substep)."""
    from robosuite.utils.control_utils import nullspace_torques, opspace_matrices, orientation_error

    return nullspace_torques, opspace_matrices, orientation_error


def _run_osc(arm: _Arm, step: _Step, model: Any, data: Any) -> np.ndarray:
    """`OperationalSpaceController.run_controller` without interpolators, term for term (the
    copies robosuite makes of values that do not change are `step`'s)."""
    nullspace_torques, opspace_matrices, orientation_error = _osc_math()
    c = arm.controller
    if c.new_update:
        _update_state(arm, model, data)
    ori_error = orientation_error(step.desired_ori, c.ee_ori_mat)
    position_error = step.desired_pos - c.ee_pos
    desired_force = np.multiply(position_error, step.kp_pos) + np.multiply(
        -c.ee_pos_vel, step.kd_pos
    )
    desired_torque = np.multiply(ori_error, step.kp_ori) + np.multiply(-c.ee_ori_vel, step.kd_ori)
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
    sid = arm.site_id
    c.ee_pos = data.site_xpos[sid].copy()
    c.ee_ori_mat = data.site_xmat[sid].reshape([3, 3]).copy()
    # One mj_jacSite for both halves; robosuite calls it once per half and again per velocity.
    jacp, jacr = arm.jacp, arm.jacr
    mujoco.mj_jacSite(model, data, jacp, jacr, sid)
    qvel = data.qvel
    c.ee_pos_vel = np.dot(jacp, qvel)
    c.ee_ori_vel = np.dot(jacr, qvel)
    c.joint_pos = _take(data.qpos, arm.qpos_index)
    c.joint_vel = _take(qvel, arm.qvel_index)
    # Fancy indexing as robosuite does, for its layouts too: these come out Fortran-ordered, and
    # the BLAS calls in the OSC math round differently on C-ordered copies of the same values.
    c.J_pos = jacp[:, arm.qvel_columns]
    c.J_ori = jacr[:, arm.qvel_columns]
    c.J_full = np.concatenate([c.J_pos, c.J_ori])
    mujoco.mj_fullM(model, arm.full_mass, data.qM)
    c.mass_matrix = arm.full_mass[arm.qvel_columns, :][:, arm.qvel_columns]
    c.new_update = False
