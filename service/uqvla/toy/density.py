"""Exact log-densities of a 2-D flow through the ODE (instantaneous change of variables).

d/ds log p_s(x_s) = -div v(x_s, s), so log p_1(x_1) = log N(x_0; 0, I) - int_0^1 div v ds.
The state is augmented with the running log-density and integrated by the shared Euler
integrator (uqvla.flow), so samples and their log-densities come from the same steps.
"""

from __future__ import annotations

import torch

from uqvla.flow import VelocityField, euler_integrate
from uqvla.toy.data import log_normal


def divergence(
    field: VelocityField, x: torch.Tensor, s: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """(v, div v) at (x, s) with the exact trace of the Jacobian (one backward pass per dim).

    Rows must not interact inside ``field`` (true for MLPs), so the gradient of the column
    sum gives each row's own partial derivatives.
    """
    with torch.enable_grad():
        xg = x.detach().requires_grad_(True)
        v = field(xg, s)
        div = torch.zeros(x.shape[0], dtype=v.dtype, device=v.device)
        for d in range(x.shape[1]):
            (grad,) = torch.autograd.grad(v[:, d].sum(), xg, retain_graph=d + 1 < x.shape[1])
            div = div + grad[:, d]
    return v.detach(), div.detach()


def sample_with_log_density(
    field: VelocityField, x0: torch.Tensor, num_steps: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """Integrate x0 (N, 2) ~ N(0, I) to x1 and return (x1, log p_1(x1)) under the flow."""
    dim = x0.shape[1]

    def augmented(z: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
        v, div = divergence(field, z[:, :dim], s)
        return torch.cat([v, -div.unsqueeze(1).to(v.dtype)], dim=1)

    z0 = torch.cat([x0, log_normal(x0).unsqueeze(1)], dim=1)
    z1 = euler_integrate(augmented, z0, num_steps)
    return z1[:, :dim], z1[:, dim]
