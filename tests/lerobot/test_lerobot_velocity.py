"""The adapter against LeRobot's own SmolVLA code paths (time convention, sampling, units)."""

from __future__ import annotations

import pytest
import torch
from lerobot.policies.common.vla_utils import make_att_2d_masks
from lerobot_support import PrefixCounter, make_observations

from uqvla.flow import euler_integrate, from_lerobot_time
from uqvla.policies.base import ObservationError


def _lerobot_prefix(member, inputs):
    """LeRobot's own prefix + KV cache, exactly as VLAFlowMatching.sample_actions builds it."""
    model = member.model
    embs, pad, att = model.embed_prefix(
        inputs["images"],
        inputs["img_masks"],
        inputs["lang_tokens"],
        inputs["lang_masks"],
        state=inputs["state"],
    )
    _, cache = model.vlm_with_expert.forward(
        attention_mask=make_att_2d_masks(pad, att),
        position_ids=torch.cumsum(pad, dim=1) - 1,
        past_key_values=None,
        inputs_embeds=[embs, None],
        use_cache=True,
    )
    return pad, cache


@torch.no_grad()
def test_velocity_is_minus_denoise_step_at_one_minus_s(tiny_members) -> None:
    member = tiny_members[0]
    obs = make_observations(2, seed=1)
    n, r = 2, 3
    ctx = member.encode(obs)
    g = torch.Generator().manual_seed(0)
    x = torch.randn(n, r, 50, 32, generator=g)
    s = torch.tensor([[0.0, 0.3, 0.9], [0.1, 0.5, 0.7]])
    v = member.velocity(ctx, x, s)
    inputs = member.prepare_inputs(obs)
    for i in range(n):
        for j in range(r):
            one = {
                k: ([t[i : i + 1] for t in val] if isinstance(val, list) else val[i : i + 1])
                for k, val in inputs.items()
            }
            pad, cache = _lerobot_prefix(member, one)
            u = member.model.denoise_step(
                prefix_pad_masks=pad,
                past_key_values=cache,
                x_t=x[i, j][None],
                timestep=torch.tensor([1.0 - float(s[i, j])]),
            )
            torch.testing.assert_close(v[i, j], -u[0], atol=2e-5, rtol=1e-4)
    # and the same through the shared adapter helper of uqvla.flow
    field = from_lerobot_time(
        lambda xx, t: member.model.denoise_step(
            prefix_pad_masks=ctx.prefix_pad_masks, past_key_values=ctx.cache, x_t=xx, timestep=t
        )
    )
    torch.testing.assert_close(
        member.velocity(ctx, x[:, :1], s[:, :1])[:, 0],
        field(x[:, 0], s[:, 0]),
        atol=2e-5,
        rtol=1e-4,
    )


@torch.no_grad()
def test_euler_with_explicit_noise_reproduces_lerobot_sample_actions(tiny_members) -> None:
    member = tiny_members[1]
    obs = make_observations(3, seed=2)
    inputs = member.prepare_inputs(obs)
    noise = torch.randn(3, 50, 32, generator=torch.Generator().manual_seed(5))
    ref = member.model.sample_actions(
        inputs["images"],
        inputs["img_masks"],
        inputs["lang_tokens"],
        inputs["lang_masks"],
        inputs["state"],
        noise=noise.clone(),
    )
    ctx = member.encode(obs)
    ours = euler_integrate(
        lambda x, s: member.velocity(ctx, x[:, None], s[:, None])[:, 0],
        noise.clone(),
        member.policy.config.num_steps,
    )
    torch.testing.assert_close(ours, ref, atol=1e-4, rtol=1e-4)
    assert ref.abs().max() > 0.5  # a real, non-degenerate trajectory
    # env units: padded dims sliced, then LeRobot's unnormalize (mean/std of the checkpoint)
    env = member.to_env_actions(ours)
    stats = member.postprocessor.steps[0].stats["action"]
    expected = ours[..., :7] * stats["std"] + stats["mean"]
    assert env.shape == (3, 50, 7)
    torch.testing.assert_close(env, expected, atol=1e-5, rtol=1e-5)


@torch.no_grad()
def test_cache_repeated_once_per_shape_and_prefix_once_per_encode(tiny_members) -> None:
    member = tiny_members[0]
    counter = PrefixCounter(member)
    try:
        ctx = member.encode(make_observations(4, seed=3))
        x = torch.randn(4, 6, 50, 32)
        for k in range(10):
            member.velocity(ctx, x, torch.full((4, 6), k / 10))
        first = ctx.expanded(6)[1]
        again = member.velocity(ctx, x, torch.full((4, 6), 0.5))
        assert ctx.expanded(6)[1] is first  # reused, not rebuilt per step
        # the cached prefix is restored after every step: the same call gives the same field
        torch.testing.assert_close(member.velocity(ctx, x, torch.full((4, 6), 0.5)), again)
        assert ctx.expanded(6)[1].layers[0].keys.shape[-2] == ctx.prefix_pad_masks.shape[1]
    finally:
        counter.close()
    assert (counter.calls, counter.rows) == (1, 4)


def test_bad_observations_name_the_field(tiny_members) -> None:
    member = tiny_members[0]
    obs = make_observations(2)
    del obs[1].images["wrist"]
    with pytest.raises(ObservationError) as e:
        member.encode(obs)
    assert e.value.field == "observation.images[wrist]"
    obs = make_observations(1)
    obs[0].state = obs[0].state[:5]
    with pytest.raises(ObservationError) as e:
        member.encode(obs)
    assert e.value.field == "observation.state"
    obs = make_observations(1)
    obs[0].images["agentview"] = obs[0].images["agentview"].astype("float32")
    with pytest.raises(ObservationError, match="uint8"):
        member.encode(obs)


def test_velocity_rejects_wrong_shapes(tiny_members) -> None:
    member = tiny_members[0]
    ctx = member.encode(make_observations(1))
    with pytest.raises(ValueError, match="x must be"):
        member.velocity(ctx, torch.zeros(1, 1, 50, 7), torch.zeros(1, 1))
    with pytest.raises(ValueError, match="observations"):
        member.velocity(ctx, torch.zeros(2, 1, 50, 32), torch.zeros(2, 1))
    with pytest.raises(ValueError, match="this member"):  # member 1 with member 0's context
        tiny_members[1].velocity(ctx, torch.zeros(1, 1, 50, 32), torch.zeros(1, 1))


@torch.no_grad()
def test_mixed_image_sizes_in_one_batch_match_each_alone(tiny_members) -> None:
    """Requests from robots with different cameras can share a batch without changing results."""
    member = tiny_members[0]
    small, large = make_observations(1, seed=30, size=96)[0], make_observations(1, seed=31)[0]
    both = member.encode([small, large])
    x = torch.randn(2, 2, 50, 32, generator=torch.Generator().manual_seed(1))
    s = torch.full((2, 2), 0.4)
    v_both = member.velocity(both, x, s)
    for n, o in enumerate((small, large)):
        alone = member.velocity(member.encode([o]), x[n : n + 1], s[n : n + 1])
        torch.testing.assert_close(v_both[n : n + 1], alone, atol=2e-5, rtol=1e-4)


def test_to_env_actions_keeps_leading_dims(tiny_members) -> None:
    member = tiny_members[0]
    x = torch.randn(2, 3, 50, 32, dtype=torch.float64)
    env = member.to_env_actions(x)
    assert env.shape == (2, 3, 50, 7) and env.dtype == torch.float64
    torch.testing.assert_close(env[1, 2], member.to_env_actions(x[1, 2][None])[0])
