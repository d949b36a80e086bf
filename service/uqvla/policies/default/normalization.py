"""Normalization statistics stored as module buffers, so they travel inside the checkpoint."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

# A dimension whose std is below this is (near-)constant in the data: leave it unscaled
# (std := 1) instead of blowing noise up by 1/eps.
MIN_STD = 1e-6


@dataclass
class Stats:
    """Mean / std of one quantity, computed from data (see uqvla.training.stats)."""

    mean: torch.Tensor
    std: torch.Tensor


class Normalizer(nn.Module):
    """(x - mean) / std and back; identity until ``set_stats`` is called."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("std", torch.ones(dim))

    def set_stats(self, mean: torch.Tensor, std: torch.Tensor) -> None:
        mean = torch.as_tensor(mean, dtype=torch.float32).reshape(-1)
        std = torch.as_tensor(std, dtype=torch.float32).reshape(-1)
        n = self.mean.shape[0]
        if mean.shape[0] > n or std.shape[0] != mean.shape[0]:
            raise ValueError(f"stats of size {mean.shape[0]} do not fit a normalizer of size {n}")
        # Stats may cover only the first dims (e.g. env action dims inside a padded model dim).
        new_mean = torch.zeros(n)
        new_std = torch.ones(n)
        new_mean[: mean.shape[0]] = mean
        new_std[: std.shape[0]] = torch.where(std < MIN_STD, torch.ones_like(std), std)
        self.mean.copy_(new_mean)
        self.std.copy_(new_std)

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean.to(x.dtype)) / self.std.to(x.dtype)

    def unnormalize(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.std.to(x.dtype) + self.mean.to(x.dtype)
