"""The ODE log-density is exact for analytic fields (closed-form Gaussian probability path)."""

import math

import pytest
import torch

from uqvla.toy.data import log_normal, log_q, mixture_means, sample_annulus
from uqvla.toy.density import divergence, sample_with_log_density

MU = torch.tensor([1.5, -0.5], dtype=torch.float64)
SIGMA2 = 0.25


def gaussian_marginal_field(x: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
    """Marginal OT velocity for data N(MU, SIGMA2 I): x_s ~ N(s MU, ((1-s)^2 + s^2 SIGMA2) I)."""
    s = s.unsqueeze(1)
    var = (1 - s) ** 2 + s**2 * SIGMA2
    mean_x1 = MU + s * SIGMA2 * (x - s * MU) / var
    return (mean_x1 - x) / (1 - s)


def test_divergence_of_linear_field_is_trace() -> None:
    a = torch.tensor([[0.3, -2.0], [1.0, -0.7]], dtype=torch.float64)
    x = torch.randn(16, 2, dtype=torch.float64)
    s = torch.rand(16, dtype=torch.float64)
    v, div = divergence(lambda z, t: z @ a.T + t.unsqueeze(1), x, s)
    torch.testing.assert_close(v, x @ a.T + s.unsqueeze(1))
    torch.testing.assert_close(div, torch.full((16,), -0.4, dtype=torch.float64))
    assert not v.requires_grad  # returned detached, ready for the next Euler step


def test_divergence_of_gaussian_field_closed_form() -> None:
    s = torch.full((8,), 0.6, dtype=torch.float64)
    x = torch.randn(8, 2, dtype=torch.float64)
    _, div = divergence(gaussian_marginal_field, x, s)
    var = (1 - 0.6) ** 2 + 0.36 * SIGMA2
    expected = 2 * (0.6 * SIGMA2 / var - 1) / (1 - 0.6)  # trace of d v / d x
    torch.testing.assert_close(div, torch.full((8,), expected, dtype=torch.float64))


def test_log_density_exact_for_gaussian_path() -> None:
    gen = torch.Generator().manual_seed(0)
    x0 = torch.randn(256, 2, generator=gen, dtype=torch.float64)
    x1, log_p = sample_with_log_density(gaussian_marginal_field, x0, num_steps=1000)
    # Exact flow map of this field: x1 = MU + sigma x0, whose density is N(MU, SIGMA2 I), so
    # log p(x1) = log N(MU + sigma x0; MU, SIGMA2 I). Euler's error is O(1 / num_steps).
    exact_x1 = MU + math.sqrt(SIGMA2) * x0
    torch.testing.assert_close(x1, exact_x1, atol=5e-3, rtol=0)
    torch.testing.assert_close(log_p, log_normal(exact_x1, MU, SIGMA2), atol=5e-3, rtol=0)
    # and it is not trivially satisfied: the base density differs by 2 log(sigma^-1) ~ 1.39
    assert (log_p - log_normal(x0)).abs().mean() > 1.0


def test_log_density_gives_closed_form_kl() -> None:
    # KL(N(MU, SIGMA2 I) || N(0, I)) = 1/2 [2 SIGMA2 - 2 - 2 log SIGMA2 + |MU|^2]
    gen = torch.Generator().manual_seed(1)
    x0 = torch.randn(4000, 2, generator=gen, dtype=torch.float64)
    x1, log_p = sample_with_log_density(gaussian_marginal_field, x0, num_steps=400)
    kl = (log_p - log_normal(x1)).mean()
    exact = 0.5 * (2 * SIGMA2 - 2 - 2 * math.log(SIGMA2) + float(MU @ MU))
    assert abs(float(kl) - exact) < 0.05 * exact


def test_toy_data_and_mixture_density() -> None:
    gen = torch.Generator().manual_seed(0)
    y = sample_annulus(5000, gen)
    r = y.norm(dim=1)
    assert r.min() >= 0.75 and r.max() <= 1.25
    # uniform in area: P(r < 1) = (1 - 0.75^2) / (1.25^2 - 0.75^2) = 0.4375
    assert abs(float((r < 1.0).double().mean()) - 0.4375) < 0.03
    y0 = torch.tensor([[1.0, 0.0]], dtype=torch.float64)
    mu1, mu2 = mixture_means(y0)
    torch.testing.assert_close(
        mu1, torch.tensor([[0.5, 0.5]], dtype=torch.float64), atol=1e-12, rtol=0
    )
    torch.testing.assert_close(
        mu2, torch.tensor([[0.5, 1.5]], dtype=torch.float64), atol=1e-12, rtol=0
    )
    x = torch.tensor([[0.5, 1.0]], dtype=torch.float64)  # 0.5 away from both means
    expected = math.log(0.5 * 2 * math.exp(-0.125) / (2 * math.pi))
    assert float(log_q(x, y0)) == pytest.approx(expected, abs=1e-12)
