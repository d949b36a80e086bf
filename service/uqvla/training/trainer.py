"""Train default-policy members and ensembles with the flow-matching loss (docs/method.md §5)."""

from __future__ import annotations

import copy
import dataclasses
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from tqdm.auto import tqdm

from uqvla.policies.default import DefaultPolicy, DefaultPolicyConfig
from uqvla.training.batch import BatchBuilder, TrainBatch, cat_batches
from uqvla.training.dataset import FrameTable
from uqvla.training.loss import TIME_SAMPLING, flow_matching_loss
from uqvla.training.sampler import ReplayMixtureSampler
from uqvla.training.schedule import make_optimizer
from uqvla.training.stats import fit_stats


@dataclass(frozen=True)
class TrainConfig:
    """Paper defaults (4,000 steps, batch 32, 200 warm-up steps, lambda = 0.5)."""

    steps: int = 4000
    batch_size: int = 32
    lr: float = 3e-4
    weight_decay: float = 1e-4
    warmup_steps: int = 200
    grad_clip: float = 1.0
    lam: float = 0.5  # probability a sample comes from D_pre
    seed: int = 0  # data order, noise and flow times
    time_sampling: str = "uniform"
    samples_per_obs: int = 1
    progress: bool = True
    # Intra-op threads while training. 1 by default: these models are too small to gain
    # from more, and on a loaded machine extra spinning threads made steps ~20x slower.
    # None leaves torch's setting alone.
    num_threads: int | None = 1
    # torch's fused AdamW kernel: ~1.5x the steps per second of the default per-tensor loop on
    # the CPU for these small models (the optimizer was ~40 % of a step); equal to it up to
    # float rounding. False gives the per-tensor loop (results of runs made before it).
    fused_optimizer: bool = True

    def __post_init__(self) -> None:
        if self.steps < 0 or self.batch_size < 1 or self.samples_per_obs < 1:
            raise ValueError("steps >= 0, batch_size >= 1 and samples_per_obs >= 1 required")
        if self.time_sampling not in TIME_SAMPLING:
            raise ValueError(f"time_sampling must be one of {TIME_SAMPLING}")


@dataclass
class TrainResult:
    losses: np.ndarray  # (steps,) per-step training loss
    seconds: float

    @property
    def final_loss(self) -> float:
        """Mean loss over the last 10 % of steps (single steps are noisy)."""
        if len(self.losses) == 0:
            return float("nan")
        k = max(1, len(self.losses) // 10)
        return float(self.losses[-k:].mean())


class MixtureBatches:
    """Draws replay-mixture batches from D_pre and D_new^(<=r) without copying the pools."""

    def __init__(
        self,
        pre: FrameTable | None,
        new: FrameTable | None,
        config: DefaultPolicyConfig,
        lam: float,
        seed: int,
    ) -> None:
        self.pools = [t for t in (pre, new) if t is not None and len(t) > 0]
        self.builders = [BatchBuilder(t, config) for t in self.pools]
        pre_n = len(pre) if pre is not None else 0
        new_n = len(new) if new is not None else 0
        self.sampler = ReplayMixtureSampler(pre_n, new_n, lam, seed)
        self.pre_n = pre_n
        self.has_pre = pre_n > 0

    def __call__(self, batch_size: int) -> TrainBatch:
        rows = self.sampler.sample(batch_size)
        if len(self.pools) == 1:
            return self.builders[0](rows - (0 if self.has_pre else self.pre_n))
        in_pre = rows < self.pre_n
        parts = []
        if in_pre.any():
            parts.append(self.builders[0](rows[in_pre]))
        if (~in_pre).any():
            parts.append(self.builders[1](rows[~in_pre] - self.pre_n))
        return cat_batches(parts)


def train_member(
    policy: DefaultPolicy,
    pre: FrameTable | None,
    new: FrameTable | None = None,
    config: TrainConfig = TrainConfig(),
    *,
    desc: str = "train",
) -> TrainResult:
    """Train ``policy`` in place from its current weights (the warm start).

    The optimizer and LR schedule are created fresh for every call (one call = one round).
    Normalization stats are NOT touched here: fit them once on a fresh policy (``fit_stats``).
    """
    batches = MixtureBatches(pre, new, policy.config, config.lam, config.seed)
    gen = torch.Generator().manual_seed(config.seed + 7_919)
    opt, sched = make_optimizer(
        policy,
        config.lr,
        config.weight_decay,
        config.warmup_steps,
        config.steps,
        fused=config.fused_optimizer,
    )
    policy.train()
    losses = np.zeros(config.steps, np.float32)
    threads = torch.get_num_threads()
    if config.num_threads:
        torch.set_num_threads(config.num_threads)
    start = time.perf_counter()
    try:
        _run_steps(policy, batches, gen, opt, sched, config, losses, desc)
    finally:
        torch.set_num_threads(threads)
        policy.eval()
    return TrainResult(losses=losses, seconds=time.perf_counter() - start)


def _run_steps(
    policy: DefaultPolicy,
    batches: MixtureBatches,
    gen: torch.Generator,
    opt: torch.optim.Optimizer,
    sched: torch.optim.lr_scheduler.LRScheduler,
    config: TrainConfig,
    losses: np.ndarray,
    desc: str,
) -> None:
    bar = tqdm(range(config.steps), desc=desc, disable=not config.progress, mininterval=1.0)
    for step in bar:
        loss = flow_matching_loss(
            policy,
            batches(config.batch_size),
            gen,
            time_sampling=config.time_sampling,
            samples_per_obs=config.samples_per_obs,
        )
        opt.zero_grad(set_to_none=True)
        loss.backward()
        if config.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(policy.parameters(), config.grad_clip)
        opt.step()
        sched.step()
        losses[step] = loss.item()
        if step % 50 == 0:
            bar.set_postfix(loss=f"{losses[max(0, step - 49) : step + 1].mean():.4f}")


def new_member(
    config: DefaultPolicyConfig, tables: Sequence[FrameTable | None], seed: int
) -> DefaultPolicy:
    """A freshly initialized member (weights from ``seed``) with stats fitted on ``tables``."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        policy = DefaultPolicy(config)
    fit_stats(policy, [t for t in tables if t is not None])
    return policy


def train_ensemble(
    pre: FrameTable | None,
    new: FrameTable | None = None,
    *,
    policy_config: DefaultPolicyConfig | None = None,
    train_config: TrainConfig = TrainConfig(),
    num_members: int = 2,
    init: Sequence[DefaultPolicy] | None = None,
) -> tuple[list[DefaultPolicy], list[TrainResult]]:
    """M members with different seeds (init weights and data order): seed + i for member i.

    With ``init`` (warm start), member i starts from a copy of ``init[i % len(init)]`` --
    one base policy fine-tuned M times, or each member from its own previous weights --
    keeping that member's normalization stats. Without it, members are fresh (needs
    ``policy_config``) with stats fitted on D_pre and D_new.
    """
    if init is None and policy_config is None:
        raise ValueError("give policy_config for fresh members or init for a warm start")
    members, results = [], []
    for i in range(num_members):
        member, result = train_ensemble_member(
            i,
            pre,
            new,
            policy_config=policy_config,
            train_config=train_config,
            init=init[i % len(init)] if init else None,
        )
        members.append(member)
        results.append(result)
    return members, results


def train_ensemble_member(
    index: int,
    pre: FrameTable | None,
    new: FrameTable | None = None,
    *,
    policy_config: DefaultPolicyConfig | None = None,
    train_config: TrainConfig = TrainConfig(),
    init: DefaultPolicy | None = None,
) -> tuple[DefaultPolicy, TrainResult]:
    """Member ``index`` of :func:`train_ensemble`, on its own: seed ``train_config.seed + index``.

    Members do not depend on each other, so they can train in separate processes and still
    equal the serial loop weight for weight.
    """
    seed = train_config.seed + index
    if init is not None:
        member = copy.deepcopy(init)
    elif policy_config is not None:
        member = new_member(policy_config, [pre, new], seed=1_000 + seed)
    else:
        raise ValueError("give policy_config for a fresh member or init for a warm start")
    cfg = dataclasses.replace(train_config, seed=seed)
    return member, train_member(member, pre, new, cfg, desc=f"member {index}")
