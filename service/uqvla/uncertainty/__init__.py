"""Epistemic uncertainty estimators: VFD (the method) and the paper's baselines."""

from uqvla.uncertainty.vfd import kappa, vfd

__all__ = ["kappa", "vfd"]
