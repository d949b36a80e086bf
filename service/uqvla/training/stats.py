"""Normalization statistics computed from training frames and written into a policy."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from uqvla.policies.default import DefaultPolicy
from uqvla.training.dataset import FrameTable


def _mean_std(arrays: Sequence[np.ndarray]) -> tuple[torch.Tensor, torch.Tensor]:
    x = np.concatenate(arrays).astype(np.float64)
    return torch.from_numpy(x.mean(0)).float(), torch.from_numpy(x.std(0)).float()


def fit_stats(policy: DefaultPolicy, tables: Sequence[FrameTable]) -> None:
    """Set state / feature / action mean-std buffers from all frames of ``tables``.

    Call this once for a fresh policy. Warm-started rounds keep the stats the weights were
    trained with (renormalizing under trained weights would silently shift the model).
    """
    tables = [t for t in tables if t is not None and len(t) > 0]
    if not tables:
        raise ValueError("cannot fit normalization stats: no frames")
    c = policy.config
    if c.state_dim:
        policy.state_norm.set_stats(*_mean_std([t.state for t in tables]))
    if c.feature_dim:
        policy.feature_norm.set_stats(*_mean_std([t.features for t in tables]))
    policy.action_norm.set_stats(*_mean_std([t.actions[:, : c.action_dim] for t in tables]))
