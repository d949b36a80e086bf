"""The calibration panels' x ticks stay readable for a saturated estimator's near-equal scores."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import pytest  # noqa: E402

from uqvla.controller.report_plots import readable_x_ticks  # noqa: E402


def _labels(values: list[float]):
    # The report's layout: one 3.2-inch panel per estimator, here the last of four.
    fig, axes = plt.subplots(1, 4, figsize=(12.8, 3.5), squeeze=False)
    ax = axes[0][-1]
    ax.scatter(values, [i / len(values) for i in range(len(values))], s=18)
    readable_x_ticks(ax, values)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    lo, hi = ax.get_xlim()
    shown = [
        (t.get_text(), t.get_window_extent(renderer))
        for t, x in zip(ax.get_xticklabels(), ax.get_xticks(), strict=True)
        if lo <= x <= hi and t.get_text()
    ]
    plt.close(fig)
    return shown


@pytest.mark.parametrize(
    "values",
    [
        # DECU in the main job's report (saturated: equal to the 5th digit)
        [0.69314698, 0.69314236, 0.69314714, 0.69312692, 0.69314479, 0.69314606],
        [-832.0, -815.0, -765.0, -740.0, -808.0],
        [3.16, 3.22, 3.75, 3.89],
        [34.4, 36.4, 43.3, 49.1],
    ],
)
def test_tick_labels_are_distinct_and_do_not_overlap(values):
    shown = _labels(values)
    texts = [text for text, _ in shown]
    assert 2 <= len(shown) <= 4, texts
    assert len(set(texts)) == len(texts), f"labels that read the same: {texts}"
    boxes = [box for _, box in shown]
    for left, right in zip(boxes, boxes[1:], strict=False):
        assert left.x1 < right.x0, f"overlapping tick labels: {texts}"


def test_equal_values_keep_the_default_formatter():
    assert _labels([0.5, 0.5, 0.5, 0.5])  # drawn without raising, at least one label
