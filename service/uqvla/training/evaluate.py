"""Held-out quality numbers for a trained member, each next to a trivial baseline.

- flow loss (eq. 3, same noise and times for both) vs the best constant velocity field,
  i.e. predicting the mean target velocity E[x1 - x0] per chunk entry;
- action MSE (env units) of chunks sampled with the shared Euler integrator (N_s steps)
  vs the ground-truth chunk, next to two observation-blind baselines: the mean chunk (the
  best constant; note a sampler pays for the data's own variance, a mean does not) and a
  ground-truth chunk of another random frame (what a perfect unconditional sampler scores).
"""

from __future__ import annotations

import numpy as np
import torch

from uqvla.flow import euler_integrate
from uqvla.policies.default import DefaultPolicy
from uqvla.training.batch import BatchBuilder
from uqvla.training.dataset import FrameTable
from uqvla.training.loss import flow_matching_terms, masked_mse


@torch.no_grad()
def evaluate_member(
    policy: DefaultPolicy,
    table: FrameTable,
    *,
    num_frames: int = 512,
    num_steps: int = 10,
    seed: int = 0,
) -> dict[str, float]:
    policy.eval()
    rng = np.random.default_rng(seed)
    rows = rng.choice(len(table), size=min(num_frames, len(table)), replace=False)
    batch = BatchBuilder(table, policy.config)(rows)
    gen = torch.Generator().manual_seed(seed)
    v, target, mask = flow_matching_terms(policy, batch, gen)
    mean_target = (target * mask).sum(0, keepdim=True) / mask.sum(0, keepdim=True).clamp_min(1)
    c = policy.config
    ctx = policy.encode_inputs(batch.inputs)
    x0 = torch.randn((len(rows), 1, c.chunk_len, c.model_action_dim), generator=gen)
    x0 = x0.to(policy.device)

    def field(x: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
        return policy.velocity(ctx, x, s[:, None])

    sampled = policy.to_env_actions(euler_integrate(field, x0, num_steps))  # (N, 1, H, D)
    truth = batch.actions[:, None].float().to(policy.device)
    m = batch.mask[:, None, :, None].float().to(policy.device)
    mean_chunk = (truth * m).sum(0, keepdim=True) / m.sum(0, keepdim=True).clamp_min(1)
    other = torch.from_numpy(np.roll(np.arange(len(rows)), 1 + len(rows) // 2))
    return {
        "flow_loss": masked_mse((v - target).pow(2), mask).item(),
        "flow_loss_mean_velocity": masked_mse((mean_target - target).pow(2), mask).item(),
        "action_mse": masked_mse((sampled - truth).pow(2), m).item(),
        "action_mse_mean_chunk": masked_mse((mean_chunk - truth).pow(2), m).item(),
        "action_mse_random_chunk": masked_mse((truth[other] - truth).pow(2), m * m[other]).item(),
        "eval_frames": float(len(rows)),
    }
