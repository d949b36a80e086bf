"""Pure-geometry helpers for the LIBERO experts: where the open fingers and the hand fit among
the other objects, and where a second object goes in a container that already holds one.

Objects are world-aligned xy boxes `(centre_xy, half_xy, top_z)` (the world AABB of their
collision geoms); everything here is numpy only, so it is tested without a simulator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# The Panda's open fingers (robosuite's collision boxes, measured at the grip site): they reach
# 3.2-6.8 cm from the grip site along the closing axis, 1.3 cm either side across it, and hang
# 1.3 cm below the grip site.
FINGER_NEAR, FINGER_FAR, FINGER_HALF_WIDTH = 0.032, 0.068, 0.013
FINGER_BELOW_GRIP = 0.013
# Half the footprint of the hand with open fingers, for paths: anything this close to the
# grip site's xy path and higher than the fingers is in the way.
HAND_REACH = 0.075


# Grip a flat object at least this far below its top.
FLAT_TOP_MARGIN = 0.006


def flat_grip_z(rule_z: float, bottom_z: float, top_z: float) -> float:
    """Grip-site height for an object whose spec asks for `rule_z`: at most FLAT_TOP_MARGIN
    below its real top (a 1.7 cm butter box gripped at its top is held by 4 mm of the pads and
    slips out), but no lower than the fingertips clear the surface it rests on. Never higher
    than `rule_z`: objects whose rule already grips them low enough keep it exactly."""
    if rule_z <= top_z - FLAT_TOP_MARGIN:
        return float(rule_z)
    return float(min(rule_z, max(top_z - FLAT_TOP_MARGIN, bottom_z + FINGER_BELOW_GRIP + 0.001)))


@dataclass(frozen=True)
class Box:
    centre: np.ndarray  # xy
    half: np.ndarray  # xy half extents
    top: float  # z of the highest point


def closing_axis(yaw: float) -> np.ndarray:
    """The xy direction the fingers close along at hand yaw `yaw` (world y at yaw 0)."""
    return np.array([-np.sin(yaw), np.cos(yaw)])


def finger_points(grip_xy: np.ndarray, yaw: float) -> np.ndarray:
    """Corners and centres of both open fingers' footprints (10 points, xy)."""
    a = closing_axis(yaw)
    n = np.array([-a[1], a[0]])
    pts = []
    for side in (1.0, -1.0):
        for along in (FINGER_NEAR, FINGER_FAR):
            for across in (-FINGER_HALF_WIDTH, FINGER_HALF_WIDTH):
                pts.append(grip_xy + side * along * a + across * n)
        pts.append(grip_xy + side * 0.5 * (FINGER_NEAR + FINGER_FAR) * a)
    return np.array(pts)


def gap_to_box(points: np.ndarray, box: Box) -> float:
    """Smallest xy distance from any of `points` to `box` (0 when a point is inside)."""
    out = np.maximum(np.abs(points - box.centre) - box.half, 0.0)
    return float(np.min(np.linalg.norm(out, axis=1)))


def finger_clearance(grip_xy: np.ndarray, yaw: float, others: list[Box]) -> float:
    """Free space (m) around the open fingers of a grasp at `grip_xy`, `yaw`."""
    pts = finger_points(np.asarray(grip_xy, dtype=np.float64), yaw)
    return min((gap_to_box(pts, b) for b in others), default=np.inf)


def best_grasp_shift(
    centre_xy: np.ndarray,
    yaw: float,
    max_shift: float,
    others: list[Box],
    *,
    wanted: float = 0.012,
    steps: int = 9,
) -> float:
    """Shift (m) of the grasp point across the closing axis (along the object's long side),
    within +-max_shift: none when the fingers already have `wanted` clearance, else the
    smallest shift that gives it, else the shift with the most clearance."""
    if max_shift <= 0.0:
        return 0.0
    a = closing_axis(yaw)
    n = np.array([-a[1], a[0]])
    shifts = np.linspace(-max_shift, max_shift, steps)
    shifts = shifts[np.argsort(np.abs(shifts), kind="stable")]
    clear = [finger_clearance(centre_xy + s * n, yaw, others) for s in shifts]
    for s, c in zip(shifts, clear, strict=True):
        if c >= wanted:
            return float(s)
    return float(shifts[int(np.argmax(clear))])


def height_over_path(
    start_xy: np.ndarray, end_xy: np.ndarray, others: list[Box], reach: float = HAND_REACH
) -> float:
    """Highest top of the boxes the hand passes over (within `reach`) on the straight xy path
    from start to end; -inf when nothing is near the path."""
    start, end = np.asarray(start_xy, dtype=np.float64), np.asarray(end_xy, dtype=np.float64)
    n = max(2, int(np.ceil(np.linalg.norm(end - start) / 0.01)) + 1)
    path = start + np.linspace(0.0, 1.0, n)[:, None] * (end - start)
    high = -np.inf
    for b in others:
        if gap_to_box(path, b) < reach:
            high = max(high, b.top)
    return float(high)


def container_slots(
    centre_xy: np.ndarray, half_xy: np.ndarray, n: int, margin: float, axis: int | None = None
) -> np.ndarray:
    """`n` drop points spread along `axis` (0: x, 1: y; default the container region's longer
    side), kept `margin` inside the region's edges; its centre for one."""
    centre = np.asarray(centre_xy, dtype=np.float64)
    if n <= 1:
        return centre[None, :]
    half = np.asarray(half_xy, dtype=np.float64)
    axis = int(np.argmax(half)) if axis is None else int(axis)
    span = max(half[axis] - margin, 0.0)
    slots = np.repeat(centre[None, :], n, axis=0)
    slots[:, axis] += np.linspace(-span, span, n)
    return slots


def pick_slot(slots: np.ndarray, occupied_xy: list[np.ndarray], from_xy: np.ndarray) -> np.ndarray:
    """The slot farthest from the objects already in the container; with an empty container
    the one nearest `from_xy` (the shorter carry)."""
    if not occupied_xy:
        return slots[int(np.argmin(np.linalg.norm(slots - from_xy, axis=1)))]
    occ = np.array(occupied_xy, dtype=np.float64)
    dist = np.min(np.linalg.norm(slots[:, None, :] - occ[None, :, :], axis=2), axis=1)
    return slots[int(np.argmax(dist))]
