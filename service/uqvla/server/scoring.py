"""The one model call the engine makes: ``score_batch`` (contract 1, the uncertainty core).

The engine knows nothing about models beyond this function; tests may inject another
callable with the same signature.
"""

from __future__ import annotations

from uqvla.uncertainty.batched import ESTIMATORS, score_batch

__all__ = ["ESTIMATORS", "score_batch"]
