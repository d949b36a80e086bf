"""Conditional flow-matching training of the toy ensemble (loss eq. 3, OT path)."""

from __future__ import annotations

import torch
from tqdm.auto import tqdm

from uqvla.toy.model import EnsembleMLP


def train_ensemble(
    model: EnsembleMLP,
    x: torch.Tensor,
    y: torch.Tensor,
    *,
    epochs: int,
    batch_size: int = 256,
    lr: float = 2e-3,
    seed: int = 0,
    progress: bool = True,
) -> list[float]:
    """Train every member on (x, y) with its own data order; returns the mean loss per epoch.

    Per sample: x0 ~ N(0, I), s ~ U[0, 1), x_s = (1 - s) x0 + s x1, target u = x1 - x0,
    loss ||v(x_s, s | y) - u||^2. The members' losses are summed, so each member receives
    exactly the gradient of its own mean loss (their parameters are disjoint). Adam with a
    cosine learning-rate decay to lr / 20.
    """
    m, n = model.num_members, x.shape[0]
    x = x.to(torch.float32)
    y = y.to(torch.float32)
    steps_per_epoch = -(-n // batch_size)
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(
        opt, T_max=epochs * steps_per_epoch, eta_min=lr / 20
    )
    gens = [torch.Generator().manual_seed(seed * 7919 + i) for i in range(m)]
    noise_gen = torch.Generator().manual_seed(seed * 7919 + 104729)
    history: list[float] = []
    bar = tqdm(range(epochs), desc=f"train M={m}", disable=not progress, unit="epoch")
    for _ in bar:
        orders = torch.stack([torch.randperm(n, generator=g) for g in gens])  # (M, N)
        total = 0.0
        for start in range(0, n, batch_size):
            idx = orders[:, start : start + batch_size]  # (M, b): each member its own batch
            x1, cond = x[idx], y[idx]
            x0 = torch.randn(x1.shape, generator=noise_gen)
            s = torch.rand(idx.shape, generator=noise_gen)
            xs = (1 - s).unsqueeze(-1) * x0 + s.unsqueeze(-1) * x1
            v = model(xs, cond, s)
            loss = (v - (x1 - x0)).pow(2).sum(-1).mean(-1).sum()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            total += loss.item() / m
        history.append(total / steps_per_epoch)
        bar.set_postfix(loss=f"{history[-1]:.3f}")
    return history
