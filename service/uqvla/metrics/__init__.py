"""Evaluation metrics (METHOD.md §6): calibration, sample efficiency, failure detection."""

from uqvla.metrics.calibration import (
    Calibration,
    calibration,
    calibration_over_seeds,
    mean_std,
    pearson,
    spearman,
)
from uqvla.metrics.failure_detection import (
    QUANTILES,
    TaskRollouts,
    calibrate_threshold,
    failure_detection,
    failure_detection_summary,
    first_exceedance,
    windowed_scores,
)
from uqvla.metrics.sample_efficiency import (
    fewer_samples,
    final_success,
    rounds_to_threshold,
    rounds_to_threshold_table,
)

__all__ = [
    "QUANTILES",
    "Calibration",
    "TaskRollouts",
    "calibrate_threshold",
    "calibration",
    "calibration_over_seeds",
    "failure_detection",
    "failure_detection_summary",
    "fewer_samples",
    "final_success",
    "first_exceedance",
    "mean_std",
    "pearson",
    "rounds_to_threshold",
    "rounds_to_threshold_table",
    "spearman",
    "windowed_scores",
]
