"""The LIBERO experts' pure geometry (uqvla_sim.envs.libero_clearance), against hand-computed
answers: finger footprints, gaps to neighbours, the grasp shift away from a carton beside a
cream cheese box, paths over a basket, container slots and the flat-box grip height."""

from __future__ import annotations

import numpy as np
import pytest

from uqvla_sim.envs.libero_clearance import (
    FINGER_BELOW_GRIP,
    FLAT_TOP_MARGIN,
    Box,
    best_grasp_shift,
    closing_axis,
    container_slots,
    finger_clearance,
    finger_points,
    flat_grip_z,
    gap_to_box,
    height_over_path,
    pick_slot,
)


def box(x: float, y: float, hx: float, hy: float, top: float = 0.6) -> Box:
    return Box(centre=np.array([x, y]), half=np.array([hx, hy]), top=top)


def test_fingers_close_along_world_y_at_yaw_zero_and_along_x_at_a_quarter_turn():
    np.testing.assert_allclose(closing_axis(0.0), [0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(closing_axis(np.pi / 2), [-1.0, 0.0], atol=1e-12)
    pts = finger_points(np.zeros(2), 0.0)
    assert pts.shape == (10, 2)
    assert sorted({round(abs(y), 3) for y in pts[:, 1]}) == [0.032, 0.05, 0.068]
    assert sorted({round(abs(x), 3) for x in pts[:, 0]}) == [0.0, 0.013]


def test_gap_to_a_box_is_zero_inside_and_euclidean_off_a_corner():
    b = box(0.0, 0.0, 0.05, 0.05)
    assert gap_to_box(np.array([[0.1, 0.0]]), b) == pytest.approx(0.05)
    assert gap_to_box(np.array([[0.01, -0.02]]), b) == 0.0
    assert gap_to_box(np.array([[0.08, 0.09]]), b) == pytest.approx(0.05)  # 3-4-5 off a corner
    # the nearest of several points counts
    assert gap_to_box(np.array([[0.3, 0.0], [0.0, 0.07]]), b) == pytest.approx(0.02)


def test_finger_clearance_depends_on_the_hand_yaw():
    b = box(0.0, 0.1, 0.02, 0.02)
    # yaw 0: the far end of a finger is at y = 0.068, the box starts at y = 0.08
    assert finger_clearance(np.zeros(2), 0.0, [b]) == pytest.approx(0.012)
    # a quarter turn: the nearest finger corner (0.032, 0.013) is 0.012 off in x, 0.067 in y
    assert finger_clearance(np.zeros(2), np.pi / 2, [b]) == pytest.approx(np.hypot(0.012, 0.067))
    assert finger_clearance(np.zeros(2), 0.0, []) == np.inf


def test_the_grasp_slides_along_the_long_side_away_from_a_carton_beside_it():
    # A carton reaching x = -0.008, over the fingers (x in -0.013..0.013). Shifts are tried
    # smallest first (0, -0.0075, 0.0075, -0.015, 0.015, -0.0225, ...); shift s moves the grip
    # to x = -s (across the y closing axis), the gap is then -s - 0.005: 0.0175 at -0.0225.
    carton = box(-0.035, 0.09, 0.027, 0.027)
    assert finger_clearance(np.zeros(2), 0.0, [carton]) == 0.0
    assert best_grasp_shift(np.zeros(2), 0.0, 0.03, [carton]) == pytest.approx(-0.0225)
    assert finger_clearance(np.array([0.0225, 0.0]), 0.0, [carton]) == pytest.approx(0.0175)
    # far enough already: no shift
    far = box(-0.06, 0.09, 0.027, 0.027)
    assert best_grasp_shift(np.zeros(2), 0.0, 0.03, [far]) == 0.0
    # a round object (no long side to slide along) is never shifted
    assert best_grasp_shift(np.zeros(2), 0.0, 0.0, [carton]) == 0.0
    # when no shift reaches the wanted clearance, the one with the most
    wall = box(0.0, 0.09, 0.2, 0.027)
    assert best_grasp_shift(np.zeros(2), 0.0, 0.03, [wall]) == 0.0  # all tie at 0: smallest


def test_height_over_path_counts_only_what_the_hand_passes_near():
    start, end = np.array([0.0, 0.0]), np.array([0.3, 0.0])
    aside = box(0.15, 0.1, 0.02, 0.02, top=0.6)  # 8 cm off the path: clear
    near = box(0.15, 0.09, 0.02, 0.02, top=0.58)  # 7 cm off: in reach of the open hand
    low = box(0.3, 0.0, 0.02, 0.02, top=0.45)
    assert height_over_path(start, end, [aside]) == -np.inf
    assert height_over_path(start, end, [aside, near]) == pytest.approx(0.58)
    assert height_over_path(start, end, [near, low]) == pytest.approx(0.58)
    assert height_over_path(end, end, [low]) == pytest.approx(0.45)  # a point path


def test_container_slots_spread_along_the_chosen_axis():
    centre, half = np.array([0.0, 0.26]), np.array([0.061, 0.061])
    np.testing.assert_allclose(container_slots(centre, half, 1, 0.028), [[0.0, 0.26]])
    np.testing.assert_allclose(
        container_slots(centre, half, 2, 0.028, axis=1), [[0.0, 0.227], [0.0, 0.293]]
    )
    np.testing.assert_allclose(
        container_slots(centre, np.array([0.08, 0.05]), 3, 0.03),
        [[-0.05, 0.26], [0, 0.26], [0.05, 0.26]],
    )


def test_pick_slot_takes_the_free_one_or_the_nearest_when_empty():
    slots = np.array([[0.0, 0.227], [0.0, 0.293]])
    np.testing.assert_allclose(pick_slot(slots, [], np.array([0.1, 0.05])), [0.0, 0.227])
    np.testing.assert_allclose(pick_slot(slots, [np.array([0.01, 0.23])], np.zeros(2)), slots[1])
    np.testing.assert_allclose(pick_slot(slots, [np.array([0.0, 0.3])], np.zeros(2)), slots[0])


def test_a_flat_box_is_gripped_below_its_top_and_a_can_where_its_spec_says():
    # butter: 1.7 cm tall on the table at 0.437; the spec's rule says its top (0.455)
    assert flat_grip_z(0.455, 0.437, 0.454) == pytest.approx(0.437 + FINGER_BELOW_GRIP + 0.001)
    # a 3 cm box: 6 mm below its top
    assert flat_grip_z(0.47, 0.437, 0.467) == pytest.approx(0.467 - FLAT_TOP_MARGIN)
    # a can (7.6 cm): the rule's height is kept
    assert flat_grip_z(0.485, 0.437, 0.513) == pytest.approx(0.485)
    # a bowl gripped 1.5 cm above an origin 1.6 mm below its geoms' bottom: never raised
    assert flat_grip_z(0.9156, 0.9016, 0.96) == 0.9156
    # a box so flat that the fingertips cannot go lower than the rule: the rule
    assert flat_grip_z(0.45, 0.44, 0.451) == 0.45
