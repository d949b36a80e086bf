"""Scripted experts: phase-by-phase waypoint following from privileged simulator state.

Every expert is a list of phases (move above, descend, close, lift, carry, release, ...). Each
phase has a target position computed from the live object poses, a gripper command and a
finish rule. The waypoints are randomized per episode from the expert's RNG (approach height,
grasp offsets, speeds, carry heights, small action noise), so demonstrations differ while the
task is still solved.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from uqvla_sim.envs.geometry import rot_z, rotation_vector

# OSC_POSE maps an action of 1 to 5 cm of position / 0.5 rad of rotation per control step.
POS_SCALE = 0.05
ROT_SCALE = 0.5
OPEN, CLOSE = -1.0, 1.0
# The Panda hand pointing straight down with its fingers closing along world y.
DOWN = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


@dataclass
class RobotView:
    eef_pos: np.ndarray  # grip site, world frame
    eef_mat: np.ndarray  # grip site orientation (the controller's frame)
    step: int


class Expert(Protocol):
    def act(self, view: RobotView) -> np.ndarray: ...

    @property
    def done(self) -> bool: ...


Vec = Callable[[], np.ndarray]


@dataclass
class Phase:
    name: str
    target: Vec  # eef position target (world), re-evaluated every step
    gripper: float
    yaw: Callable[[], float] | float = 0.0
    tol: float = 0.01  # finish when within tol (m) ...
    min_steps: int = 0  # ... and at least this many steps in the phase
    max_steps: int = 80  # give up on the tolerance after this many steps
    speed: float = 1.0  # multiplies the expert's gain; < 1 for careful moves
    finish_when: Callable[[], bool] | None = None  # optional extra finish rule
    rot_tol: float = 10.0  # also require the hand's orientation error (rad) below this
    check: Callable[[], bool] | None = None  # verified when the phase ends ...
    retry_to: int = 0  # ... and on failure the expert goes back to this phase


class WaypointExpert:
    """Follows the phases with a saturated proportional controller in OSC delta space."""

    def __init__(
        self,
        phases: list[Phase],
        rng: np.random.Generator,
        *,
        gain: float | None = None,
        action_noise: float = 0.03,
    ) -> None:
        self.phases = phases
        self.rng = rng
        self.gain = float(gain if gain is not None else rng.uniform(9.0, 13.0))
        self.max_speed = float(rng.uniform(0.7, 1.0))
        self.action_noise = action_noise
        self.index = 0
        self.in_phase = 0
        self.retries = 0
        self.max_retries = 3

    @property
    def done(self) -> bool:
        return self.index >= len(self.phases)

    @property
    def phase_name(self) -> str:
        return self.phases[self.index].name if not self.done else "done"

    def act(self, view: RobotView) -> np.ndarray:
        while not self.done:
            phase = self.phases[self.index]
            err = phase.target() - view.eef_pos
            yaw = phase.yaw() if callable(phase.yaw) else phase.yaw
            rot_err = float(np.linalg.norm(orientation_error(view.eef_mat, yaw)))
            reached = (
                np.linalg.norm(err) < phase.tol
                and rot_err < phase.rot_tol
                and self.in_phase >= phase.min_steps
            )
            if phase.finish_when is not None:
                reached = reached or (self.in_phase >= phase.min_steps and phase.finish_when())
            if reached or self.in_phase >= phase.max_steps:
                self.in_phase = 0
                if (
                    phase.check is not None
                    and not phase.check()
                    and self.retries < self.max_retries
                ):
                    self.retries += 1  # e.g. the grasp missed: go around again
                    self.index = phase.retry_to
                else:
                    self.index += 1
                continue
            break
        if self.done:
            return hold_action(self.phases[-1].gripper if self.phases else OPEN)
        self.in_phase += 1
        return self._servo(view, phase, err)

    def _servo(self, view: RobotView, phase: Phase, err: np.ndarray) -> np.ndarray:
        pos = err / POS_SCALE * self.gain * phase.speed / 10.0
        pos = np.clip(pos, -self.max_speed, self.max_speed)
        yaw = phase.yaw() if callable(phase.yaw) else phase.yaw
        rot = orientation_action(view.eef_mat, yaw)
        noise = self.rng.normal(0.0, self.action_noise, size=6)
        action = np.concatenate([pos + noise[:3], rot + noise[3:] * 0.3, [phase.gripper]])
        return np.clip(action, -1.0, 1.0)


def orientation_error(eef_mat: np.ndarray, yaw: float) -> np.ndarray:
    """World-frame axis-angle from the hand's orientation to 'pointing down, rotated by yaw'."""
    return rotation_vector(rot_z(yaw) @ DOWN @ eef_mat.T)


def orientation_action(eef_mat: np.ndarray, yaw: float, gain: float = 1.5) -> np.ndarray:
    return np.clip(orientation_error(eef_mat, yaw) * gain / ROT_SCALE, -1.0, 1.0)


def hold_action(gripper: float) -> np.ndarray:
    a = np.zeros(7)
    a[-1] = gripper
    return a


def const(v: np.ndarray) -> Vec:
    v = np.array(v, dtype=np.float64)
    return lambda: v


# ---- phase builders shared by the suites ---------------------------------------------


@dataclass
class GraspPlan:
    """Randomized parameters of one pick (drawn once per episode)."""

    approach_height: float
    grasp_offset: np.ndarray  # xy offset from the object's centre (m)
    grasp_depth: float  # eef z relative to the grasp reference height
    lift_height: float
    close_steps: int
    yaw_jitter: float


def draw_grasp_plan(rng: np.random.Generator, *, max_offset: float = 0.004) -> GraspPlan:
    return GraspPlan(
        approach_height=float(rng.uniform(0.07, 0.12)),
        grasp_offset=rng.uniform(-max_offset, max_offset, size=2),
        grasp_depth=float(rng.uniform(-0.004, 0.004)),
        lift_height=float(rng.uniform(0.12, 0.18)),
        close_steps=int(rng.integers(8, 12)),
        yaw_jitter=float(rng.uniform(-0.08, 0.08)),
    )


def pick_phases(
    obj_pos: Vec,
    grasp_z: Callable[[], float],
    yaw: Callable[[], float],
    plan: GraspPlan,
    table_z: float,
    lifted: Callable[[], bool] | None = None,
) -> list[Phase]:
    """Move above, descend, close, lift straight up; retry from the top if `lifted` fails."""
    frozen: dict[str, np.ndarray] = {}

    def reopen() -> np.ndarray:
        frozen.clear()  # a retry re-reads the object's pose
        return above()

    def above() -> np.ndarray:
        p = obj_pos()
        return np.array([*(p[:2] + plan.grasp_offset), grasp_z() + plan.approach_height])

    def at_grasp() -> np.ndarray:
        p = obj_pos()
        return np.array([*(p[:2] + plan.grasp_offset), grasp_z() + plan.grasp_depth])

    def closing() -> np.ndarray:
        # Hold where the fingers closed instead of chasing an object that shifts in the grip.
        if "close" not in frozen:
            frozen["close"] = at_grasp()
            frozen["yaw"] = np.array(yaw() + plan.yaw_jitter)
        return frozen["close"]

    def lift_target() -> np.ndarray:
        p = closing()
        return np.array([p[0], p[1], table_z + plan.lift_height])

    def g_yaw() -> float:
        # Live object yaw while approaching, frozen once the fingers close on it.
        return float(frozen["yaw"]) if "yaw" in frozen else yaw() + plan.yaw_jitter

    return [
        Phase("open", reopen, OPEN, g_yaw, tol=0.03, min_steps=4, max_steps=60),
        Phase("above", above, OPEN, g_yaw, tol=0.006, rot_tol=0.08, max_steps=80),
        Phase("descend", at_grasp, OPEN, g_yaw, tol=0.006, max_steps=60, speed=0.7),
        Phase(
            "close",
            closing,
            CLOSE,
            g_yaw,
            tol=1.0,
            min_steps=plan.close_steps,
            max_steps=plan.close_steps,
        ),
        Phase("lift", lift_target, CLOSE, g_yaw, tol=0.015, max_steps=60, check=lifted, retry_to=0),
    ]


@dataclass
class PlacePlan:
    carry_height: float
    place_offset: np.ndarray
    release_height: float
    release_steps: int
    retreat_height: float


def draw_place_plan(rng: np.random.Generator, *, max_offset: float = 0.01) -> PlacePlan:
    return PlacePlan(
        carry_height=float(rng.uniform(0.0, 0.05)),
        place_offset=rng.uniform(-max_offset, max_offset, size=2),
        release_height=float(rng.uniform(0.005, 0.015)),
        release_steps=int(rng.integers(6, 10)),
        retreat_height=float(rng.uniform(0.08, 0.14)),
    )


def place_phases(
    goal_xy: Vec,
    release_z: Callable[[], float],
    carry_z: float,
    yaw: Callable[[], float] | float,
    plan: PlacePlan,
    holding: Callable[[], bool] | None = None,
) -> list[Phase]:
    """Carry above the goal, lower, open, retreat upward; if the object is dropped on the
    way (`holding` fails), go back to phase 0 (the pick)."""

    def over() -> np.ndarray:
        g = goal_xy()
        return np.array([*(g[:2] + plan.place_offset), carry_z + plan.carry_height])

    def lower() -> np.ndarray:
        g = goal_xy()
        return np.array([*(g[:2] + plan.place_offset), release_z() + plan.release_height])

    frozen: dict[str, np.ndarray] = {}

    def release() -> np.ndarray:
        if "r" not in frozen:
            frozen["r"] = lower()
        return frozen["r"]

    def retreat() -> np.ndarray:
        r = release()
        return np.array([r[0], r[1], r[2] + plan.retreat_height])

    return [
        Phase("carry", over, CLOSE, yaw, tol=0.012, max_steps=100, check=holding),
        Phase("lower", lower, CLOSE, yaw, tol=0.008, max_steps=60, speed=0.7, check=holding),
        Phase(
            "release",
            release,
            OPEN,
            yaw,
            tol=1.0,
            min_steps=plan.release_steps,
            max_steps=plan.release_steps,
        ),
        Phase("retreat", retreat, OPEN, yaw, tol=0.02, max_steps=40),
    ]


class PushExpert:
    """Closed-loop pushing with a closed gripper: get behind the object, push it toward the
    goal along the live object->goal line, back off and re-approach when it slips sideways."""

    def __init__(
        self,
        obj_pos: Vec,
        goal_xy: Vec,
        half_size: float,
        table_z: float,
        rng: np.random.Generator,
        *,
        goal_tol: float = 0.012,
    ) -> None:
        self.obj_pos = obj_pos
        self.goal_xy = goal_xy
        self.half = half_size
        self.table_z = table_z
        self.rng = rng
        self.goal_tol = goal_tol
        self.clearance = float(rng.uniform(0.025, 0.035))
        self.z_high = table_z + float(rng.uniform(0.08, 0.12))
        self.z_push = table_z + float(rng.uniform(0.02, 0.026))
        self.gain = float(rng.uniform(9.0, 12.0))
        self.push_speed = float(rng.uniform(0.55, 0.8))
        self.action_noise = 0.02
        self.mode = "rise"
        self.retries = 0

    @property
    def done(self) -> bool:
        return self.mode == "done"

    def _direction(self) -> np.ndarray:
        d = self.goal_xy()[:2] - self.obj_pos()[:2]
        n = np.linalg.norm(d)
        return d / n if n > 1e-6 else np.array([1.0, 0.0])

    def act(self, view: RobotView) -> np.ndarray:
        obj = self.obj_pos()
        d = self._direction()
        pre = obj[:2] - d * (self.half + self.clearance)
        yaw = float((np.arctan2(d[1], d[0]) + np.pi / 2) % np.pi - np.pi / 2)
        eef = view.eef_pos
        dist_goal = np.linalg.norm(self.goal_xy()[:2] - obj[:2])
        speed = 1.0
        if self.mode == "rise":
            target = np.array([eef[0], eef[1], self.z_high])
            if eef[2] > self.z_high - 0.015:
                self.mode = "above"
        if self.mode == "above":
            target = np.array([*pre, self.z_high])
            if np.linalg.norm(target - eef) < 0.01:
                self.mode = "descend"
        if self.mode == "descend":
            target = np.array([*pre, self.z_push])
            speed = 0.7
            if np.linalg.norm(target - eef) < 0.008:
                self.mode = "push"
        if self.mode == "push":
            rel = eef[:2] - obj[:2]
            along = float(rel @ d)
            lateral = float(np.linalg.norm(rel - along * d))
            if dist_goal < self.goal_tol:
                self.mode = "retreat"
            elif lateral > 0.018 or along > -self.half * 0.6:
                self.mode = "rise"  # lost the object: come around again
                self.retries += 1
                target = np.array([eef[0], eef[1], self.z_high])
            else:
                # OSC is compliant: a small delta does not beat the object's friction, so
                # push with a fixed effort along the object->goal line (less near the goal),
                # plus a correction that keeps the hand on that line.
                effort = self.push_speed * float(np.clip(dist_goal / 0.04, 0.6, 1.0))
                line_point = obj[:2] - d * (self.half + 0.006)
                lateral_fix = (line_point - eef[:2]) - ((line_point - eef[:2]) @ d) * d
                xy = effort * d + np.clip(lateral_fix / POS_SCALE * 1.5, -0.3, 0.3)
                z = np.clip((self.z_push - eef[2]) / POS_SCALE * self.gain / 10.0, -1.0, 1.0)
                rot = orientation_action(view.eef_mat, yaw)
                noise = self.rng.normal(0.0, self.action_noise, size=3)
                return np.clip(np.concatenate([[*xy, z] + noise, rot, [CLOSE]]), -1.0, 1.0)
        if self.mode == "retreat":
            back = eef[:2] - d * 0.04
            target = np.array([*back, self.z_high])
            if eef[2] > self.z_high - 0.02:
                self.mode = "done"
        if self.mode == "done":
            return hold_action(CLOSE)
        pos = np.clip((target - eef) / POS_SCALE * self.gain * speed / 10.0, -1.0, 1.0)
        rot = orientation_action(view.eef_mat, yaw)
        noise = self.rng.normal(0.0, self.action_noise, size=3)
        return np.clip(np.concatenate([pos + noise, rot, [CLOSE]]), -1.0, 1.0)
