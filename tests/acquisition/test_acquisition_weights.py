"""Power-law task weights and GU's shift against hand-computed values."""

import numpy as np
import pytest

from uqvla.acquisition import shift_scores_for_gu, task_weights


def test_power_law_weights_exact() -> None:
    # U = (1, 2, 3), tau = 2: (1, 4, 9) / 14
    np.testing.assert_allclose(
        task_weights(np.array([1.0, 2.0, 3.0]), 2.0), [1 / 14, 4 / 14, 9 / 14]
    )
    # tau = 1 is proportional, tau = 0.5 uses square roots
    np.testing.assert_allclose(task_weights(np.array([1.0, 3.0]), 1.0), [0.25, 0.75])
    np.testing.assert_allclose(task_weights(np.array([1.0, 4.0]), 0.5), [1 / 3, 2 / 3])


def test_power_law_is_not_softmax() -> None:
    # softmax would depend on differences; the power law depends on ratios only
    np.testing.assert_allclose(task_weights(np.array([10.0, 20.0]), 1.0), [1 / 3, 2 / 3])
    np.testing.assert_allclose(task_weights(np.array([1.0, 2.0]), 1.0), [1 / 3, 2 / 3])


def test_negative_scores_are_clipped_to_zero() -> None:
    np.testing.assert_allclose(task_weights(np.array([-5.0, 1.0, 3.0]), 1.0), [0.0, 0.25, 0.75])


def test_tau_zero_and_all_zero_are_uniform() -> None:
    np.testing.assert_allclose(task_weights(np.array([1.0, 2.0, 7.0, 0.0]), 0.0), [0.25] * 4)
    np.testing.assert_allclose(task_weights(np.array([0.0, 0.0, 0.0]), 2.5), [1 / 3] * 3)
    np.testing.assert_allclose(task_weights(np.array([-1.0, -2.0]), 1.0), [0.5, 0.5])


def test_large_tau_does_not_overflow() -> None:
    w = task_weights(np.array([1e200, 2e200]), 3.0)
    np.testing.assert_allclose(w, [1 / 9, 8 / 9])


@pytest.mark.parametrize("tau", [-0.5, float("nan"), float("inf")])
def test_bad_tau_names_tau(tau: float) -> None:
    with pytest.raises(ValueError, match="tau"):
        task_weights(np.array([1.0, 2.0]), tau)


def test_bad_scores_name_the_field() -> None:
    with pytest.raises(ValueError, match="task_scores"):
        task_weights(np.array([]), 1.0)
    with pytest.raises(ValueError, match="task_scores"):
        task_weights(np.array([1.0, np.nan]), 1.0)


def test_gu_shift_exact() -> None:
    # raw (-10, -6, -2): min -10, range 8 -> (0, 4, 8) + 0.08
    np.testing.assert_allclose(
        shift_scores_for_gu(np.array([-10.0, -6.0, -2.0])), [0.08, 4.08, 8.08]
    )
    # all equal: all zero, so the weights fall back to uniform
    shifted = shift_scores_for_gu(np.array([-3.0, -3.0]))
    np.testing.assert_allclose(shifted, [0.0, 0.0])
    np.testing.assert_allclose(task_weights(shifted, 1.0), [0.5, 0.5])
