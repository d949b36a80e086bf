"""VFD and sum-of-KL maps over a grid of conditioning inputs y."""

from __future__ import annotations

import torch
from tqdm.auto import tqdm

from uqvla.toy.data import log_q
from uqvla.toy.density import sample_with_log_density
from uqvla.toy.model import EnsembleMLP
from uqvla.uncertainty import vfd


def make_grid(size: int, extent: float) -> tuple[torch.Tensor, torch.Tensor]:
    """A size x size grid on [-extent, extent]^2: (axis values (size,), points (size*size, 2)).

    Points are row-major with y2 along rows and y1 along columns, so
    ``values.reshape(size, size)`` is an image with origin at the lower left.
    """
    axis = torch.linspace(-extent, extent, size, dtype=torch.float64)
    y2, y1 = torch.meshgrid(axis, axis, indexing="ij")
    return axis, torch.stack([y1.reshape(-1), y2.reshape(-1)], dim=1)


@torch.no_grad()
def vfd_map(
    model: EnsembleMLP,
    grid: torch.Tensor,
    *,
    num_samples: int,
    num_steps: int,
    seed: int,
    progress: bool = True,
) -> torch.Tensor:
    """VFD (eq. 10, two-way) at every grid point with the shared ``uqvla.uncertainty.vfd``.

    The M fields at a grid point are the members' velocities with y fixed; every member
    integrates its own batch of ``num_samples`` noise draws.
    """
    gen = torch.Generator().manual_seed(seed)
    m = model.num_members
    out = torch.empty(grid.shape[0], dtype=torch.float64)
    for g in tqdm(range(grid.shape[0]), desc="VFD grid", disable=not progress, unit="pt"):
        y = grid[g].to(torch.float32)
        x0 = torch.randn(m, num_samples, 2, generator=gen)
        out[g] = vfd([model.field(i, y) for i in range(m)], x0, num_steps=num_steps).double()
    return out


def kl_map(
    model: EnsembleMLP,
    grid: torch.Tensor,
    *,
    num_samples: int,
    num_steps: int,
    seed: int,
    chunk: int = 65536,
    progress: bool = True,
) -> torch.Tensor:
    """Monte Carlo sum_i KL(p^i(. | y) || q(. | y)) at every grid point.

    For member i: x ~ p^i by integrating noise through its ODE, log p^i(x) from the same
    integration with the exact 2-D divergence, log q(x | y) exact; KL_i(y) is the mean of
    log p^i - log q over ``num_samples`` draws per grid point.
    """
    gen = torch.Generator().manual_seed(seed)
    cond = grid.repeat_interleave(num_samples, dim=0)  # (G*S, 2), grid-major
    total = torch.zeros(grid.shape[0], dtype=torch.float64)
    for i in tqdm(range(model.num_members), desc="KL members", disable=not progress):
        x0 = torch.randn(cond.shape[0], 2, generator=gen)
        gaps = []
        for start in range(0, cond.shape[0], chunk):
            y = cond[start : start + chunk]
            field = model.field(i, y.to(torch.float32))
            x1, log_p = sample_with_log_density(field, x0[start : start + chunk], num_steps)
            gaps.append(log_p.double() - log_q(x1.double(), y))
        total += torch.cat(gaps).view(grid.shape[0], num_samples).mean(dim=1)
    return total
