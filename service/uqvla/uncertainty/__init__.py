"""Epistemic uncertainty estimators: VFD (the method) and the paper's baselines.

``vfd`` is the model-agnostic definition over velocity callables; ``score_batch`` is the
batched path for real ensemble members (contract 1); ``baselines`` holds the pure scores.
"""

from uqvla.uncertainty.batched import ESTIMATORS, BatchedResult, sample_actions, score_batch
from uqvla.uncertainty.vfd import kappa, vfd

__all__ = ["ESTIMATORS", "BatchedResult", "kappa", "sample_actions", "score_batch", "vfd"]
