"""The OSC substep's arithmetic as one numba call, checked against numpy on first use.

`robosuite_osc_substep` already does robosuite's arithmetic without robosuite's Python around
it, but still as ~45 small numpy calls per substep (copies, fancy indexing, products, clips),
each costing about a microsecond of interpreter and dispatch time: ~1.3 ms of a 3.8-ms control
step, against ~2.4 ms for MuJoCo's and robosuite's compiled code. The kernel
(`robosuite_osc_kernel`) does the same operations in the same order inside one compiled
function, calling robosuite's own numba OSC functions (`orientation_error`, `opspace_matrices`,
`nullspace_torques`) directly. The in-between substeps run it, and so does the policy step
(`osc_policy_step`), around robosuite's own `set_goal` and bookkeeping.

Why it gives the same bits:
- elementwise arithmetic is IEEE in both (numba compiles without fast-math, so no products are
  fused into FMAs or sums reordered); the clips follow numpy's NaN rule;
- the matrix-vector products are `np.dot` in both, which numba hands to BLAS as numpy does;
- every array the OSC math reads has numpy's layout: the Jacobians and the mass matrix come out
  of robosuite's fancy indexing Fortran-ordered, and BLAS rounds differently on C-ordered copies
  of the same values, so they are built Fortran-ordered here too.

numba's `np.dot` calls scipy's BLAS, not numpy's own copy, so the two could differ on some
machine. `robosuite_osc_substep` therefore runs both paths on the first in-between substep of
every arm it sees (`_fused_matches`) and uses the kernel for that arm only where every output
and control came out equal bit for bit; `tests/sim/test_sim_robosuite_stepping.py` compares
whole episodes with robosuite's `env.step` on top.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np


@functools.cache
def fused_substep() -> Any:
    """The compiled kernel (None where numba or robosuite's jitted OSC functions are missing)."""
    try:
        from robosuite.utils.control_utils import (
            nullspace_torques,
            opspace_matrices,
            orientation_error,
        )
    except ImportError:
        return None
    if not all(
        hasattr(f, "py_func") for f in (nullspace_torques, opspace_matrices, orientation_error)
    ):
        return None  # robosuite's macros turned numba off: its functions are plain Python
    try:
        from uqvla_sim.envs.robosuite_osc_kernel import kernel
    except ImportError:  # numba without the BLAS it needs for np.dot (scipy)
        return None
    return kernel


# The controller's attributes the kernel's outputs become, in its return order.
CONTROLLER_OUTPUTS = (
    "ee_pos",
    "ee_ori_mat",
    "ee_pos_vel",
    "ee_ori_vel",
    "joint_pos",
    "joint_vel",
    "J_pos",
    "J_ori",
    "J_full",
    "mass_matrix",
    "torques",
)


def same_bits(a: tuple, b: tuple) -> bool:
    """Whether two output tuples hold equal arrays, bit for bit (NaNs and signed zeros included),
    with equal memory layouts."""
    if len(a) != len(b):
        return False
    for x, y in zip(a, b, strict=True):
        x, y = np.asarray(x), np.asarray(y)
        if x.shape != y.shape or x.dtype != y.dtype:
            return False
        if (
            x.flags.f_contiguous != y.flags.f_contiguous
            or x.flags.c_contiguous != y.flags.c_contiguous
        ):
            return False
        if x.tobytes() != y.tobytes():
            return False
    return True


def run_kernel(arm: Any, step: Any, data: Any, current_action: np.ndarray, ctrl: np.ndarray):
    """The fused kernel on MuJoCo's state after mj_step1, mj_jacSite and mj_fullM; writes the
    controls into `ctrl`, returns the controller's new attributes, the robot's torques and the
    gripper's action."""
    c = arm.controller
    return fused_substep()(
        *_state_inputs(arm, data),
        data.qfrc_bias,
        step.desired_pos,
        step.desired_ori,
        step.kp_pos,
        step.kd_pos,
        step.kp_ori,
        step.kd_ori,
        c.initial_joint,
        bool(c.uncoupling),
        arm.torque_low,
        arm.torque_high,
        current_action,
        step.grip,
        arm.grip_low,
        arm.grip_high,
        ctrl,
        arm.grip_actuator_indices,
        arm.joint_actuator_indices,
        arm.grip_bias,
        arm.grip_weight,
    )


def read_state(arm: Any, data: Any) -> tuple:
    """The controller's state (`Controller.update()` after its forward), compiled."""
    from uqvla_sim.envs.robosuite_osc_kernel import controller_state

    return controller_state(*_state_inputs(arm, data))


def _state_inputs(arm: Any, data: Any) -> tuple:
    """What the controller's state is computed from, in the kernels' argument order."""
    return (
        data.site_xpos,
        data.site_xmat,
        arm.site_id,
        arm.jacp,
        arm.jacr,
        data.qpos,
        data.qvel,
        arm.full_mass,
        arm.qpos_indices,
        arm.qvel_columns,
    )


def apply_state(arm: Any, state: tuple) -> None:
    c = arm.controller
    for name, value in zip(CONTROLLER_OUTPUTS[:-1], state, strict=True):  # all but the torques
        setattr(c, name, value)
    c.new_update = False  # Controller.update: set_goal and the OSC law read this state


def push_recent(robot: Any, action: np.ndarray) -> None:
    """SingleArm.control's policy-step bookkeeping (robosuite 1.4), line for line."""
    from robosuite.utils import transform_utils as T

    c = robot.controller
    robot.recent_qpos.push(robot._joint_positions)
    robot.recent_actions.push(action)
    robot.recent_torques.push(robot.torques)
    robot.recent_ee_forcetorques.push(np.concatenate((robot.ee_force, robot.ee_torque)))
    robot.recent_ee_pose.push(np.concatenate((c.ee_pos, T.mat2quat(c.ee_ori_mat))))
    robot.recent_ee_vel.push(np.concatenate((c.ee_pos_vel, c.ee_ori_vel)))
    robot.recent_ee_vel_buffer.push(np.concatenate((c.ee_pos_vel, c.ee_ori_vel)))
    diffs = np.vstack(
        [
            robot.recent_ee_acc.current,
            robot.control_freq * np.diff(robot.recent_ee_vel_buffer.buf, axis=0),
        ]
    )
    ee_acc = np.array(
        [np.convolve(col, np.ones(10) / 10.0, mode="valid")[0] for col in diffs.transpose()]
    )
    robot.recent_ee_acc.push(ee_acc)


def apply_outputs(arm: Any, out: tuple) -> None:
    c = arm.controller
    for name, value in zip(CONTROLLER_OUTPUTS, out, strict=False):
        setattr(c, name, value)
    arm.robot.torques, arm.gripper.current_action = out[len(CONTROLLER_OUTPUTS) :]
    c.new_update = True  # Controller.run_controller: the next substep reads the state again


def fused_matches(arm: Any, step: Any, data: Any, action_before: np.ndarray) -> bool:
    """Whether the kernel, run on the state numpy's path just read (the Jacobian and mass-matrix
    buffers still hold it), gives every output and control numpy's path left, bit for bit."""
    c = arm.controller
    ctrl = np.array(data.ctrl)
    try:
        out = run_kernel(arm, step, data, action_before, ctrl)
    except Exception:  # noqa: BLE001 - a kernel that cannot compile here is not used here
        return False
    reference = tuple(getattr(c, name) for name in CONTROLLER_OUTPUTS) + (
        arm.robot.torques,
        arm.gripper.current_action,
    )
    return same_bits(reference, out) and ctrl.tobytes() == np.asarray(data.ctrl).tobytes()
