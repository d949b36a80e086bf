"""Flow-matching loss convention, schedule, seeded training, warm starts, ensembles, CLI."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
import torch

from uqvla.ensemble import load_ensemble
from uqvla.policies.default import DefaultPolicy, DefaultPolicyConfig
from uqvla.policies.default.inputs import InputBatch
from uqvla.training import (
    TrainConfig,
    evaluate_member,
    flow_matching_loss,
    load_frames,
    new_member,
    train_ensemble,
    train_member,
)
from uqvla.training.batch import TrainBatch
from uqvla.training.cli import main as cli_main
from uqvla.training.loss import sample_time
from uqvla.training.schedule import make_optimizer
from uqvla.training.synthetic import make_synthetic_dataset

LOW = DefaultPolicyConfig(
    chunk_len=8,
    cameras=(),
    feature_dim=6,
    context_dim=32,
    hidden_dim=64,
    num_blocks=2,
    vocab_size=128,
)
FAST = TrainConfig(steps=40, batch_size=16, warmup_steps=5, progress=False)


@pytest.fixture(scope="module")
def roots(tmp_path_factory):
    base = tmp_path_factory.mktemp("train")
    pre = make_synthetic_dataset(
        base / "pre", num_episodes=6, episode_len=30, cameras=("wrist",), image_size=(16, 16)
    )
    new = make_synthetic_dataset(
        base / "new",
        num_episodes=2,
        episode_len=30,
        cameras=("wrist",),
        image_size=(16, 16),
        seed=9,
    )
    return pre, new


@pytest.fixture(scope="module")
def tables(roots):
    pre, new = roots
    kw = {"cameras": ("wrist",), "image_size": (16, 16), "progress": False}
    return load_frames(pre, **kw), load_frames(new, **kw)


def _batch(actions: torch.Tensor, mask: torch.Tensor, feature_dim: int = 6) -> TrainBatch:
    b = actions.shape[0]
    inputs = InputBatch(
        images={},
        state=torch.zeros(b, 8),
        features=torch.zeros(b, feature_dim),
        token_ids=torch.zeros(0, dtype=torch.long),
        token_offsets=torch.zeros(b, dtype=torch.long),
    )
    return TrainBatch(inputs, actions, mask)


def test_loss_convention_is_s0_noise_s1_data() -> None:
    """For one data point x1*, the exact OT field is v(x, s) = (x1* - x) / (1 - s) (s=0 noise).

    Plugging it in must give zero loss; the opposite time convention would not.
    """
    policy = DefaultPolicy(LOW)
    x1 = torch.randn(LOW.chunk_len, 7)
    policy.velocity = lambda ctx, x, s: (x1 - x) / (1 - s)[..., None, None]  # type: ignore[method-assign]
    batch = _batch(x1.expand(4, -1, -1).clone(), torch.ones(4, LOW.chunk_len, dtype=torch.bool))
    loss = flow_matching_loss(policy, batch, torch.Generator().manual_seed(0), samples_per_obs=3)
    assert loss.item() < 1e-8
    flipped = lambda ctx, x, s: (x1 - x) / s[..., None, None]  # noqa: E731  (s=1 noise reading)
    policy.velocity = flipped  # type: ignore[method-assign]
    assert flow_matching_loss(policy, batch, torch.Generator().manual_seed(0)).item() > 0.1


def test_loss_ignores_padded_steps() -> None:
    """Errors past the episode end are excluded (an elementwise field isolates the entries)."""
    policy = DefaultPolicy(LOW)
    policy.velocity = lambda ctx, x, s: 0.5 * x  # type: ignore[method-assign]
    acts = torch.randn(3, LOW.chunk_len, 7)
    mask = torch.ones(3, LOW.chunk_len, dtype=torch.bool)
    mask[:, 5:] = False
    other = acts.clone()
    other[:, 5:] += 100.0  # garbage where the mask says "padding"
    l1 = flow_matching_loss(policy, _batch(acts, mask), torch.Generator().manual_seed(1))
    l2 = flow_matching_loss(policy, _batch(other, mask), torch.Generator().manual_seed(1))
    assert torch.equal(l1, l2)
    l3 = flow_matching_loss(
        policy, _batch(other, torch.ones_like(mask)), torch.Generator().manual_seed(1)
    )
    assert l3 > 10 * l1


def test_time_sampling_ranges() -> None:
    g = torch.Generator().manual_seed(0)
    u = sample_time((20000,), "uniform", g)
    b = sample_time((20000,), "beta", g)
    assert u.min() >= 0 and u.max() < 1 and abs(u.mean() - 0.5) < 0.01
    # s = 1 - (0.001 + 0.999 Beta(1.5, 1)): E[Beta(1.5,1)] = 0.6 -> E[s] = 1 - 0.001 - 0.5994
    assert b.min() >= 0 and b.max() <= 0.999 and abs(b.mean() - 0.3996) < 0.01
    with pytest.raises(ValueError):
        sample_time((2,), "lognormal", g)


def test_cosine_schedule_with_warmup() -> None:
    model = torch.nn.Linear(2, 2)
    opt, sched = make_optimizer(model, lr=1.0, weight_decay=0.0, warmup_steps=4, total_steps=14)
    lrs = []
    for _ in range(14):
        lrs.append(opt.param_groups[0]["lr"])
        opt.step()
        sched.step()
    assert lrs[:4] == pytest.approx([0.25, 0.5, 0.75, 1.0])
    assert lrs[4] == pytest.approx(1.0) and lrs[9] == pytest.approx(
        0.5 * (1 + math.cos(math.pi * 0.5))
    )
    assert lrs[13] == pytest.approx(0.5 * (1 + math.cos(math.pi * 0.9)))
    assert all(a >= b for a, b in zip(lrs[4:], lrs[5:], strict=False))


def test_new_member_fits_stats(tables) -> None:
    pre, new = tables
    p = new_member(
        dataclasses.replace(LOW, cameras=("wrist",), image_size=(16, 16)), [pre, new], seed=0
    )
    all_actions = np.concatenate([pre.actions, new.actions])
    np.testing.assert_allclose(p.action_norm.mean.numpy(), all_actions.mean(0), atol=1e-5)
    std = all_actions.std(0)
    np.testing.assert_allclose(p.action_norm.std.numpy(), np.where(std < 1e-6, 1.0, std), rtol=1e-4)
    np.testing.assert_allclose(
        p.state_norm.mean.numpy(), np.concatenate([pre.state, new.state]).mean(0), atol=1e-5
    )


def test_training_is_seeded_and_warm_starts(tables) -> None:
    pre, new = tables
    cfg = dataclasses.replace(LOW, cameras=("wrist",), image_size=(16, 16), cnn_channels=(4, 8))
    a, b = new_member(cfg, [pre], seed=0), new_member(cfg, [pre], seed=0)
    ra = train_member(a, pre, new, FAST)
    rb = train_member(b, pre, new, FAST)
    assert np.array_equal(ra.losses, rb.losses)
    for (k, va), vb in zip(a.state_dict().items(), b.state_dict().values(), strict=True):
        assert torch.equal(va, vb), k
    c = new_member(cfg, [pre], seed=0)
    rc = train_member(c, pre, new, dataclasses.replace(FAST, seed=1))  # other data order / noise
    assert not np.array_equal(ra.losses, rc.losses)
    # Warm start: training continues from the given weights (zero steps change nothing).
    before = {k: v.clone() for k, v in a.state_dict().items()}
    train_member(a, pre, new, dataclasses.replace(FAST, steps=0))
    assert all(torch.equal(before[k], v) for k, v in a.state_dict().items())
    train_member(a, pre, new, dataclasses.replace(FAST, steps=3))
    assert not torch.equal(before["in_proj.weight"], a.in_proj.weight)
    assert torch.equal(before["action_norm.mean"], a.action_norm.mean)  # stats fixed on warm start


def test_fused_adamw_matches_the_per_tensor_loop_and_is_deterministic(tables) -> None:
    """The fused kernel (the default) is the same AdamW update up to float rounding, and gives
    the same weights on every run and at any thread count (its kernel is elementwise)."""
    pre, new = tables
    cfg = dataclasses.replace(LOW, cameras=("wrist",), image_size=(16, 16), cnn_channels=(4, 8))
    assert FAST.fused_optimizer
    trained = {}
    for name, fused, threads in (("loop", False, 1), ("fused", True, 1), ("fused2", True, 2)):
        member = new_member(cfg, [pre], seed=0)
        config = dataclasses.replace(FAST, fused_optimizer=fused, num_threads=threads)
        opt, _ = make_optimizer(member, 1e-3, 0.0, 1, 10, fused=fused)
        assert opt.defaults["fused"] is (True if fused else None)
        trained[name] = (train_member(member, pre, new, config), member.state_dict())
    (loop, w_loop), (fused, w_fused), (fused2, w_fused2) = trained.values()
    np.testing.assert_allclose(fused.losses, loop.losses, rtol=1e-3, atol=1e-4)
    changed = 0
    for key, value in w_loop.items():
        np.testing.assert_allclose(w_fused[key], value, rtol=1e-3, atol=1e-4, err_msg=key)
        changed += not torch.equal(w_fused[key], value)
    assert changed > 0  # really the other kernel: the rounding differs somewhere
    again = new_member(cfg, [pre], seed=0)
    assert np.array_equal(train_member(again, pre, new, FAST).losses, fused.losses)
    assert all(torch.equal(v, again.state_dict()[k]) for k, v in w_fused.items())
    # thread counts change the matmuls' rounding, not the optimizer's: loss curves stay close
    np.testing.assert_allclose(fused2.losses, fused.losses, rtol=1e-3, atol=1e-4)


@pytest.mark.slow
def test_low_dim_training_beats_trivial_baselines(tables) -> None:
    pre, _ = tables
    cfg = dataclasses.replace(LOW, hidden_dim=128)
    policy = new_member(cfg, [pre], seed=0)
    result = train_member(
        policy,
        pre,
        None,
        TrainConfig(steps=400, batch_size=32, lr=1e-3, warmup_steps=20, progress=False),
    )
    assert result.final_loss < result.losses[:20].mean()
    m = evaluate_member(policy, pre, num_frames=128)
    assert m["flow_loss"] < 0.8 * m["flow_loss_mean_velocity"]
    assert m["action_mse"] < 0.7 * m["action_mse_mean_chunk"]


def test_train_ensemble_members_differ_and_warm_start(tables) -> None:
    pre, new = tables
    cfg = dataclasses.replace(LOW, cameras=())
    members, results = train_ensemble(pre, new, policy_config=cfg, train_config=FAST, num_members=2)
    assert len(members) == 2 and len(results) == 2
    assert not torch.equal(members[0].in_proj.weight, members[1].in_proj.weight)
    base = members[0]
    warm, _ = train_ensemble(
        pre, new, train_config=dataclasses.replace(FAST, steps=2), num_members=2, init=[base]
    )
    assert warm[0] is not base and not torch.equal(warm[0].in_proj.weight, warm[1].in_proj.weight)
    with pytest.raises(ValueError, match="policy_config"):
        train_ensemble(pre, new)


def test_mismatched_dataset_is_rejected(tables) -> None:
    pre, _ = tables
    p = DefaultPolicy(dataclasses.replace(LOW, state_dim=9))
    with pytest.raises(ValueError, match="observation.state"):
        train_member(p, pre, None, FAST)
    p = DefaultPolicy(dataclasses.replace(LOW, cameras=("agentview",)))
    with pytest.raises(ValueError, match="agentview"):
        train_member(p, pre, None, FAST)


@pytest.mark.slow
def test_cli_writes_a_loadable_ensemble(roots, tmp_path, capsys) -> None:
    pre, new = roots
    out = tmp_path / "ens"
    args = ["--pre", str(pre), "--new", str(new), "--out", str(out), "--members", "2", "--steps", "5",
            "--batch", "4", "--lam", "0.5", "--chunk-len", "6", "--warmup", "2", "--eval"]  # fmt: skip
    assert cli_main(args) == 0
    ens = load_ensemble(out)
    assert len(ens) == 2 and ens.version == "ens"
    assert (
        ens.spec.cameras == ("wrist",)
        and ens.spec.image_size == (16, 16)
        and ens.spec.feature_dim == 6
    )
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines() if x.startswith("{")]
    assert [x["member"] for x in lines] == [0, 1] and "action_mse" in lines[0]
    # Next round: warm start from that ensemble, low-dim config is kept from --init.
    out2 = tmp_path / "ens2"
    assert (
        cli_main(
            [
                "--pre",
                str(pre),
                "--new",
                str(new),
                "--out",
                str(out2),
                "--init",
                str(out),
                "--steps",
                "2",
                "--batch",
                "4",
            ]
        )
        == 0
    )
    assert load_ensemble(out2).spec == ens.spec
