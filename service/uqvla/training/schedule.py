"""AdamW + cosine learning rate with linear warm-up, re-created for every training call."""

from __future__ import annotations

import math

import torch


def make_optimizer(
    model: torch.nn.Module,
    lr: float,
    weight_decay: float,
    warmup_steps: int,
    total_steps: int,
    *,
    fused: bool = False,
) -> tuple[torch.optim.Optimizer, torch.optim.lr_scheduler.LambdaLR]:
    """``fused``: torch's one-kernel AdamW. On the CPU, torch's default is the per-tensor loop,
    which spent ~40 % of a default-policy step (docs/benchmarks.md, "Member training step"); the
    fused kernel gives the same update up to float rounding (last-bit differences)."""
    kwargs = {"fused": True} if fused else {}
    opt = torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=weight_decay, **kwargs)

    def factor(step: int) -> float:
        if step < warmup_steps:
            return (step + 1) / warmup_steps
        progress = (step - warmup_steps) / max(1, total_steps - warmup_steps)
        return 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress)))

    return opt, torch.optim.lr_scheduler.LambdaLR(opt, factor)
