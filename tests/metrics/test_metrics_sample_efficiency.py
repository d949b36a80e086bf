"""Sample-efficiency formula, rounds-to-threshold table and final SR by hand."""

import pytest

from uqvla.metrics import (
    fewer_samples,
    final_success,
    rounds_to_threshold,
    rounds_to_threshold_table,
)

A = [0.1, 0.2, 0.3, 0.4, 0.5]  # rounds 1..5
B = [0.3, 0.5, 0.5, 0.6, 0.6]


def test_rounds_to_threshold() -> None:
    assert rounds_to_threshold(B, 0.5) == 2
    assert rounds_to_threshold(B, 0.3) == 1
    assert rounds_to_threshold(B, 0.7) is None
    assert rounds_to_threshold(B, 0.3, first_round=0) == 0


def test_fewer_samples_paper_formula() -> None:
    # r1=3: SR_A=.3, B reaches it at r2=1 -> 2/3; r1=4: .4 -> r2=2 -> 1/2; r1=5: .5 -> r2=2 -> 3/5
    assert fewer_samples(A, B) == pytest.approx((2 / 3 + 1 / 2 + 3 / 5) / 3)
    # A never beats B earlier: r2 >= r1 counts as 0
    assert fewer_samples(B, A) == 0.0
    # unreached threshold counts as 0: r1=5 needs .9
    assert fewer_samples([0.1, 0.2, 0.3, 0.4, 0.9], B) == pytest.approx((2 / 3 + 1 / 2 + 0) / 3)
    # identical curves: r2 == r1 at best, so no savings
    assert fewer_samples(A, A) == 0.0


def test_fewer_samples_needs_three_rounds() -> None:
    with pytest.raises(ValueError, match="sr_a"):
        fewer_samples([0.1, 0.2], [0.3, 0.4])
    with pytest.raises(ValueError, match="sr_a"):
        fewer_samples([0.0, 0.1, 0.2], [0.3, 0.4, 0.5], first_round=0)  # r1 = 0 is undefined


def test_rounds_to_threshold_table_over_seeds() -> None:
    seeds = [[0.3, 0.5, 0.6], [0.5, 0.5, 0.7], [0.1, 0.2, 0.3]]
    table = rounds_to_threshold_table({"vfd": seeds}, [0.5, 0.8])
    assert table["vfd"][0.5] == {"mean": 1.5, "std": 0.5, "reached": 2, "seeds": 3}
    assert table["vfd"][0.8] == {"mean": None, "std": None, "reached": 0, "seeds": 3}


def test_final_success() -> None:
    assert final_success([[0.1, 0.6], [0.2, 0.8]]) == pytest.approx((0.7, 0.1))
