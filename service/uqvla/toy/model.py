"""M small MLP velocity fields v_i(x, s | y) trained side by side (one batched forward).

Members share nothing but the code: each has its own weights (stacked on a leading member
axis and applied with batched matmuls), its own initialisation seed and its own data order.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from uqvla.flow import VelocityField

IN_DIM = 5  # x (2) + y (2) + s (1)
OUT_DIM = 2


class EnsembleMLP(nn.Module):
    def __init__(self, num_members: int, hidden: int = 64, depth: int = 3, seed: int = 0) -> None:
        super().__init__()
        if num_members < 1 or hidden < 1 or depth < 1:
            raise ValueError("num_members, hidden and depth must be >= 1")
        self.num_members = num_members
        sizes = [IN_DIM] + [hidden] * depth + [OUT_DIM]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:], strict=True):
            w = torch.empty(num_members, fan_in, fan_out)
            b = torch.empty(num_members, 1, fan_out)
            bound = 1.0 / math.sqrt(fan_in)  # nn.Linear's default init
            for m in range(num_members):
                g = torch.Generator().manual_seed(seed * 1000 + m)
                w[m].uniform_(-bound, bound, generator=g)
                b[m].uniform_(-bound, bound, generator=g)
            self.weights.append(nn.Parameter(w))
            self.biases.append(nn.Parameter(b))

    @staticmethod
    def inputs(x: torch.Tensor, y: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
        return torch.cat([x, y, s.unsqueeze(-1)], dim=-1)

    def forward(self, x: torch.Tensor, y: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
        """All members at once: x, y (M, N, 2), s (M, N) -> v (M, N, 2)."""
        h = self.inputs(x, y, s)
        last = len(self.weights) - 1
        for k, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            h = torch.baddbmm(b, h, w)
            if k < last:
                h = torch.nn.functional.silu(h)
        return h

    def member(self, i: int, x: torch.Tensor, y: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
        """Member i alone: x, y (N, 2), s (N,) -> v (N, 2)."""
        h = self.inputs(x, y, s)
        last = len(self.weights) - 1
        for k, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            h = torch.addmm(b[i, 0], h, w[i])
            if k < last:
                h = torch.nn.functional.silu(h)
        return h

    def field(self, i: int, y: torch.Tensor) -> VelocityField:
        """Member i's velocity field f(x, s) -> v with y fixed (y: (2,) or one row per x)."""

        def f(x: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
            cond = y.expand(x.shape[0], -1) if y.dim() == 1 else y
            return self.member(i, x, cond.to(x.dtype), s.to(x.dtype))

        return f
