"""Baseline scores (METHOD.md §3) against hand-computed cases."""

from __future__ import annotations

import math

import pytest
import torch

from uqvla.uncertainty.baselines import ace, action_l2, decu, gu


def t(values) -> torch.Tensor:
    return torch.tensor(values, dtype=torch.float64)


# ------------------------------------------------------------------------------- Action-L2

M0 = [[[0.0, 0.0]], [[3.0, 4.0]]]  # member 0: C = 2 chunks of H = 1, D = 2
M1 = [[[0.0, 0.0]], [[0.0, 1.0]]]
M2 = [[[0.0, 0.0]], [[0.0, 0.0]]]


def test_action_l2_two_members_is_the_mean_euclidean_cross_distance() -> None:
    # |0-0| = 0, |0-(0,1)| = 1, |(3,4)-0| = 5, |(3,4)-(0,1)| = sqrt(18); mean over C^2 = 4.
    got = action_l2(t([[M0, M1]]))
    assert got.shape == (1,) and got.dtype == torch.float64
    assert float(got[0]) == pytest.approx((6 + math.sqrt(18)) / 4, rel=1e-12)


def test_action_l2_three_members_averages_every_ordered_pair_without_self_pairs() -> None:
    d01 = (6 + math.sqrt(18)) / 4
    d02 = (0 + 0 + 5 + 5) / 4
    d12 = (0 + 0 + 1 + 1) / 4
    got = action_l2(t([[M0, M1, M2]]))
    assert float(got[0]) == pytest.approx((d01 + d02 + d12) / 3, rel=1e-12)


def test_action_l2_is_zero_for_identical_deterministic_members_and_batched() -> None:
    same = [[[[1.0, 2.0]]] * 2] * 2  # 2 members, C = 2 copies of the same chunk
    got = action_l2(t([same, [M0, M1]]))
    assert float(got[0]) == 0.0
    assert float(got[1]) == pytest.approx((6 + math.sqrt(18)) / 4, rel=1e-12)


def test_action_l2_rejects_bad_shapes() -> None:
    with pytest.raises(ValueError, match="at least 2 members"):
        action_l2(t([[M0]]))
    with pytest.raises(ValueError, match=r"\(N, M, C, H, D\)"):
        action_l2(t([M0, M1]))


# ------------------------------------------------------------------------------------- ACE


def ace_chunks(deltas_xyz: list[list[list[float]]]) -> torch.Tensor:
    """(C, H, 3) position deltas -> (1, C, H, 7) chunks (dims 3-6 must be ignored)."""
    d = t(deltas_xyz)
    rest = torch.full((*d.shape[:2], 4), 123.0, dtype=torch.float64)
    return torch.cat([d, rest], dim=-1)[None]


def test_ace_bins_integrated_positions_per_step_and_averages_entropy() -> None:
    # Step 1: x offsets 0, 1, 0.5, 1 (range 1 -> cell 0.03 -> cells 0, 33, 16, 33); y, z constant.
    #   frequencies 1/4, 1/2, 1/4 -> 1.5 bits.
    # Step 2: deltas bring every sample to x = 2 -> one bin -> 0 bits. Mean over H: 0.75.
    deltas = [
        [[0.0, 0, 0], [1.0, 0, 0]],
        [[1.0, 0, 0], [0.0, 0, 0]],
        [[0.5, 0, 0], [0.5, 0, 0]],
        [[1.0, 0, 0], [0.0, 0, 0]],
    ]
    got = ace(ace_chunks(deltas), t([[1.0, 2.0, 3.0]]))
    assert got.shape == (1,)
    assert float(got[0]) == pytest.approx(0.75, abs=1e-12)


def test_ace_uses_all_three_axes_and_per_axis_cells() -> None:
    # One step. Offsets (x, y, z): (0,0,0), (0,1,0), (1,0,0.5), (1,0.01,0.5).
    # Cells: x 0.03, y 0.03, z 0.015 -> (0,0,0), (0,33,0), (33,0,33), (33,0,33).
    # Bins {s0}, {s1}, {s2, s3}: frequencies 1/4, 1/4, 1/2 -> 1.5 bits.
    deltas = [[[0.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]], [[1.0, 0.0, 0.5]], [[1.0, 0.01, 0.5]]]
    assert float(ace(ace_chunks(deltas), t([[0.0, 0.0, 0.0]]))[0]) == pytest.approx(1.5)
    # Four distinct bins -> log2(4) = 2 bits.
    deltas[3] = [[1.0, 0.5, 0.5]]
    assert float(ace(ace_chunks(deltas), t([[0.0, 0.0, 0.0]]))[0]) == pytest.approx(2.0)


def test_ace_scale_of_the_samples_does_not_matter_and_constant_samples_give_zero() -> None:
    deltas = [[[0.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]], [[1.0, 0.0, 0.5]], [[1.0, 0.01, 0.5]]]
    chunks = ace_chunks(deltas)
    scaled = chunks.clone()
    scaled[..., :3] *= 1e-3  # cells follow the empirical range
    zero = torch.zeros(1, 3, dtype=torch.float64)
    assert float(ace(scaled, zero)[0]) == pytest.approx(float(ace(chunks, zero)[0]))
    constant = ace_chunks([[[0.2, -0.1, 0.3]]] * 5)  # zero range on every axis
    assert float(ace(constant, t([[0.5, 0.5, 0.5]]))[0]) == 0.0


def test_ace_rejects_bad_shapes() -> None:
    with pytest.raises(ValueError, match="eef_position"):
        ace(ace_chunks([[[0.0, 0, 0]]] * 2), torch.zeros(1, 2))
    with pytest.raises(ValueError, match="D >= 3"):
        ace(torch.zeros(1, 2, 3, 2), torch.zeros(1, 3))


# ------------------------------------------------------------------------------------ DECU


def test_decu_two_members_hand_case() -> None:
    # Sample 1: v0 = 0, v1 = 1 -> D = [[0,1],[1,0]] -> d = -log((1 + e^-1) / 2).
    # Sample 2: identical velocities -> d = -log((1 + 1) / 2) = 0.
    v = t([[[[[0.0]], [[0.0]]], [[[1.0]], [[0.0]]]]])  # (N=1, M=2, C=2, H=1, D=1)
    want = -math.log((1 + math.exp(-1)) / 2) / 2
    assert float(decu(v)[0]) == pytest.approx(want, rel=1e-12)


def test_decu_three_members_far_apart_stays_finite() -> None:
    # v = (0, 100, 100): D_01 = D_02 = 1e4, D_12 = 0.
    # rows: log(1/3 (1 + 2e^-1e4)) = log(1/3); log(1/3 (e^-1e4 + 2)) = log(2/3) (twice).
    v = t([[[[[0.0, 0.0]]], [[[60.0, 80.0]]], [[[60.0, 80.0]]]]])  # |(60, 80)| = 100
    want = -(math.log(1 / 3) + 2 * math.log(2 / 3)) / 3
    assert float(decu(v)[0]) == pytest.approx(want, rel=1e-12)


def test_decu_identical_members_give_zero() -> None:
    v = torch.randn(2, 1, 4, 3, 2, dtype=torch.float64).expand(2, 3, 4, 3, 2)
    assert torch.equal(decu(v), torch.zeros(2, dtype=torch.float64))


# -------------------------------------------------------------------------------------- GU


def test_gu_hand_case_unbiased_variance_and_eps() -> None:
    # Sample 1: members (0, 1) and (2, 1): var (unbiased) = (2, 0).
    # Sample 2: members (1, 1) and (1, 3): var = (0, 2). Both give log(2 + 1e-8) + log(1e-8).
    a = t([[[[[0.0, 1.0]], [[1.0, 1.0]]], [[[2.0, 1.0]], [[1.0, 3.0]]]]])  # (1, M=2, C=2, 1, 2)
    want = math.log(2 + 1e-8) + math.log(1e-8)
    assert float(gu(a)[0]) == pytest.approx(want, rel=1e-12)


def test_gu_three_members() -> None:
    # values 1, 2, 4: mean 7/3, unbiased var = (16 + 1 + 25) / 9 / 2 = 7/3.
    a = t([[[[[1.0]]], [[[2.0]]], [[[4.0]]]]])
    assert float(gu(a)[0]) == pytest.approx(math.log(7 / 3 + 1e-8), rel=1e-12)


def test_gu_needs_two_members() -> None:
    with pytest.raises(ValueError, match="at least 2 members"):
        gu(torch.zeros(1, 1, 2, 3, 4))
