"""The compiled kernel of `robosuite_osc_fused` (imported lazily: it imports numba and robosuite).

Module-level functions, so numba caches their machine code between processes.
"""

from __future__ import annotations

import numba
import numpy as np
from robosuite.utils.control_utils import nullspace_torques, opspace_matrices, orientation_error


@numba.njit(cache=True)
def _clip(x, low, high):
    # numpy's clip for floats: max then min, a NaN operand passed through
    out = np.empty_like(x)
    for i in range(x.shape[0]):
        v = x[i]
        if not np.isnan(v):
            lo = low[i]
            v = v if v > lo else lo
        if not np.isnan(v):
            hi = high[i]
            v = v if v < hi else hi
        out[i] = v
    return out


@numba.njit(cache=True)
def controller_state(
    site_xpos, site_xmat, sid, jacp, jacr, qpos, qvel, full_mass, qpos_index, qvel_index
):
    """`Controller.update()` after its forward: the end effector's pose and velocities, the joints,
    the Jacobians and the mass matrix, given `mj_jacSite`'s `jacp`, `jacr` and `mj_fullM`'s
    `full_mass`."""
    ee_pos = site_xpos[sid].copy()
    ee_ori_mat = site_xmat[sid].reshape((3, 3)).copy()
    ee_pos_vel = np.dot(jacp, qvel)
    ee_ori_vel = np.dot(jacr, qvel)
    n = qvel_index.shape[0]
    joint_pos = np.empty(qpos_index.shape[0])
    for i in range(qpos_index.shape[0]):
        joint_pos[i] = qpos[qpos_index[i]]
    joint_vel = np.empty(n)
    for i in range(n):
        joint_vel[i] = qvel[qvel_index[i]]
    # Fortran-ordered, as numpy's fancy indexing leaves them (transposes of C buffers)
    j_pos = np.empty((n, 3)).T
    j_ori = np.empty((n, 3)).T
    j_full = np.empty((n, 6)).T
    mass = np.empty((n, n)).T
    for j in range(n):
        col = qvel_index[j]
        for r in range(3):
            j_pos[r, j] = jacp[r, col]
            j_ori[r, j] = jacr[r, col]
            j_full[r, j] = jacp[r, col]
            j_full[r + 3, j] = jacr[r, col]
        for i in range(n):
            mass[i, j] = full_mass[qvel_index[i], col]
    return (
        ee_pos,
        ee_ori_mat,
        ee_pos_vel,
        ee_ori_vel,
        joint_pos,
        joint_vel,
        j_pos,
        j_ori,
        j_full,
        mass,
    )


@numba.njit(cache=True)
def kernel(
    site_xpos,
    site_xmat,
    sid,
    jacp,
    jacr,
    qpos,
    qvel,
    full_mass,
    qpos_index,
    qvel_index,
    qfrc_bias,
    desired_pos,
    desired_ori,
    kp_pos,
    kd_pos,
    kp_ori,
    kd_ori,
    initial_joint,
    uncoupling,
    torque_low,
    torque_high,
    current_action,
    grip,
    grip_low,
    grip_high,
    ctrl,
    grip_actuators,
    joint_actuators,
    grip_bias,
    grip_weight,
):
    """One in-between substep's controller update, OSC law, clips and controls (written into
    ``ctrl``), given MuJoCo's state after ``mj_step1``, ``mj_jacSite`` (``jacp``, ``jacr``) and
    ``mj_fullM`` (``full_mass``)."""
    state = controller_state(
        site_xpos, site_xmat, sid, jacp, jacr, qpos, qvel, full_mass, qpos_index, qvel_index
    )
    ee_pos, ee_ori_mat, ee_pos_vel, ee_ori_vel, joint_pos, joint_vel, j_pos, j_ori, j_full, mass = (
        state
    )
    n = qvel_index.shape[0]
    # OperationalSpaceController.run_controller, term for term
    ori_error = orientation_error(desired_ori, ee_ori_mat)
    position_error = desired_pos - ee_pos
    desired_force = np.multiply(position_error, kp_pos) + np.multiply(-ee_pos_vel, kd_pos)
    desired_torque = np.multiply(ori_error, kp_ori) + np.multiply(-ee_ori_vel, kd_ori)
    lambda_full, lambda_pos, lambda_ori, nullspace_matrix = opspace_matrices(
        mass, j_full, j_pos, j_ori
    )
    if uncoupling:
        decoupled_wrench = np.concatenate(
            (np.dot(lambda_pos, desired_force), np.dot(lambda_ori, desired_torque))
        )
    else:
        decoupled_wrench = np.dot(lambda_full, np.concatenate((desired_force, desired_torque)))
    bias = np.empty(n)
    for i in range(n):
        bias[i] = qfrc_bias[qvel_index[i]]
    torques = np.dot(j_full.T, decoupled_wrench) + bias
    torques += nullspace_torques(mass, nullspace_matrix, initial_joint, joint_pos, joint_vel)
    # SingleArm.control: clipped torques; PandaGripper.format_action's clipped action
    robot_torques = _clip(torques, torque_low, torque_high)
    action = _clip(current_action + grip, grip_low, grip_high)
    # Manipulator.grip_action and SingleArm.control: the gripper's, then the arm's controls
    for i in range(grip_actuators.shape[0]):
        ctrl[grip_actuators[i]] = grip_bias[i] + grip_weight[i] * action[i]
    for i in range(joint_actuators.shape[0]):
        ctrl[joint_actuators[i]] = robot_torques[i]
    return state + (torques, robot_torques, action)
