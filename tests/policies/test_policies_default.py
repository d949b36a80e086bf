"""The default policy: validation, encode-once broadcasting, normalization, checkpoints."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from uqvla.flow import euler_integrate
from uqvla.policies.base import FlowPolicy, ObservationError
from uqvla.policies.default import (
    DefaultPolicy,
    DefaultPolicyConfig,
    load_member,
    save_member,
    tokenize,
)
from uqvla_client.types import Observation

SMALL = DefaultPolicyConfig(
    chunk_len=8,
    image_size=(32, 32),
    context_dim=32,
    hidden_dim=64,
    num_blocks=2,
    cnn_channels=(8, 16),
    vocab_size=256,
    feature_dim=4,
)


def make_obs(config: DefaultPolicyConfig, rng: np.random.Generator, **over) -> Observation:
    h, w = config.image_size
    fields = {
        "state": rng.normal(size=config.state_dim).astype(np.float32),
        "instruction": "put the red bowl on the plate",
        "images": {c: rng.integers(0, 256, (h, w, 3), dtype=np.uint8) for c in config.cameras},
        "features": rng.normal(size=config.feature_dim).astype(np.float32)
        if config.feature_dim
        else None,
    }
    fields.update(over)
    return Observation(**fields)


@pytest.fixture
def policy() -> DefaultPolicy:
    torch.manual_seed(0)
    return DefaultPolicy(SMALL).eval()


def test_default_config_matches_issue_defaults() -> None:
    c = DefaultPolicyConfig()
    assert (c.chunk_len, c.action_dim, c.model_action_dim, c.state_dim) == (50, 7, 7, 8)
    assert c.cameras == ("agentview", "wrist") and c.image_size == (128, 128)
    assert DefaultPolicyConfig.from_dict(json.loads(json.dumps(c.to_dict()))) == c
    with pytest.raises(ValueError, match="model_action_dim"):
        DefaultPolicyConfig(action_dim=7, model_action_dim=6)
    with pytest.raises(ValueError, match="unknown"):
        DefaultPolicyConfig.from_dict({"bogus": 1})


def test_implements_flow_policy_protocol(policy: DefaultPolicy) -> None:
    assert isinstance(policy, FlowPolicy)
    assert policy.spec.kind == "uqvla.default"
    assert policy.spec.cameras == SMALL.cameras and policy.spec.feature_dim == 4
    assert policy.device == torch.device("cpu")


def test_velocity_shape_and_context_broadcast(policy: DefaultPolicy) -> None:
    rng = np.random.default_rng(0)
    obs = [make_obs(SMALL, rng) for _ in range(3)]
    ctx = policy.encode(obs)
    x = torch.randn(3, 4, SMALL.chunk_len, SMALL.model_action_dim)
    s = torch.rand(3, 4)
    with torch.no_grad():
        v = policy.velocity(ctx, x, s)
        assert v.shape == x.shape and v.dtype == x.dtype
        # Trajectory r of observation n must equal evaluating that pair alone: the context
        # broadcasts over R and observations do not leak into each other.
        ctx1 = policy.encode([obs[1]])
        v_single = policy.velocity(ctx1, x[1:2, 2:3], s[1:2, 2:3])
    torch.testing.assert_close(v[1:2, 2:3], v_single, rtol=1e-5, atol=1e-5)


def test_encode_runs_once_per_observation(policy: DefaultPolicy) -> None:
    """Integrating many steps and samples never calls the encoders again."""
    calls = {"n": 0}
    orig = policy.image_encoder.forward

    def counting(*a, **k):
        calls["n"] += 1
        return orig(*a, **k)

    policy.image_encoder.forward = counting  # type: ignore[method-assign]
    rng = np.random.default_rng(1)
    ctx = policy.encode([make_obs(SMALL, rng) for _ in range(2)])
    assert calls["n"] == len(SMALL.cameras)  # one batched call per camera
    x0 = torch.randn(2, 5, SMALL.chunk_len, SMALL.model_action_dim)
    with torch.no_grad():
        euler_integrate(lambda x, s: policy.velocity(ctx, x, s[:, None].expand(2, 5)), x0, 10)
    assert calls["n"] == len(SMALL.cameras)


def test_inputs_change_the_context(policy: DefaultPolicy) -> None:
    """Every modality reaches the context (a dead input would be a silent bug)."""
    rng = np.random.default_rng(2)
    base = make_obs(SMALL, rng)
    variants = {
        "state": dataclasses.replace(base, state=base.state + 1.0),
        "features": dataclasses.replace(base, features=base.features + 1.0),
        "instruction": dataclasses.replace(base, instruction="open the top drawer"),
        "wrist": dataclasses.replace(
            base, images={**base.images, "wrist": 255 - base.images["wrist"]}
        ),
    }
    with torch.no_grad():
        c0 = policy.encode([base]).cond
        for name, obs in variants.items():
            assert not torch.allclose(policy.encode([obs]).cond, c0), name


def test_resize_when_image_size_differs(policy: DefaultPolicy) -> None:
    rng = np.random.default_rng(3)
    big = make_obs(SMALL, rng)
    # A 64x64 image made of 2x2 blocks area-resizes exactly to the 32x32 one.
    big_images = {c: np.repeat(np.repeat(im, 2, 0), 2, 1) for c, im in big.images.items()}
    mixed = dataclasses.replace(
        big, images={"agentview": big_images["agentview"], "wrist": big.images["wrist"]}
    )
    with torch.no_grad():
        c_small = policy.encode([big]).cond
        c_big = policy.encode([mixed]).cond
        c_both = policy.encode([mixed, big]).cond  # mixed sizes inside one batch
    torch.testing.assert_close(c_big, c_small)
    torch.testing.assert_close(c_both[1:], c_small)


@pytest.mark.parametrize(
    ("over", "field"),
    [
        ({"images": {"agentview": np.zeros((32, 32, 3), np.uint8)}}, "observation.images[wrist]"),
        (
            {
                "images": {
                    "agentview": np.zeros((32, 32, 3), np.uint8),
                    "wrist": np.zeros((32, 32, 3), np.float32),
                }
            },
            "observation.images[wrist]",
        ),
        (
            {
                "images": {
                    "agentview": np.zeros((32, 32), np.uint8),
                    "wrist": np.zeros((32, 32, 3), np.uint8),
                }
            },
            "observation.images[agentview]",
        ),
        ({"state": np.zeros(7, np.float32)}, "observation.state"),
        ({"state": np.array([np.nan] + [0.0] * 7, np.float32)}, "observation.state"),
        ({"features": None}, "observation.features"),
        ({"features": np.array([0.0, np.inf, 0.0, 0.0], np.float32)}, "observation.features"),
        ({"features": np.zeros(5, np.float32)}, "observation.features"),
        ({"instruction": 3}, "observation.instruction"),
    ],
)
def test_bad_observations_name_the_field(policy: DefaultPolicy, over: dict, field: str) -> None:
    rng = np.random.default_rng(4)
    good = make_obs(SMALL, rng)
    bad = make_obs(SMALL, rng, **over)
    with pytest.raises(ObservationError) as err:
        policy.encode([good, bad])
    assert err.value.field == field
    assert "observation 1" in str(err.value)


def test_low_dim_model_ignores_images() -> None:
    cfg = dataclasses.replace(SMALL, cameras=())
    p = DefaultPolicy(cfg).eval()
    assert not hasattr(p, "image_encoder")
    obs = Observation(state=np.zeros(8), features=np.zeros(4), instruction="")
    with torch.no_grad():
        ctx = p.encode([obs])
        v = p.velocity(ctx, torch.zeros(1, 2, 8, 7), torch.zeros(1, 2))
    assert v.shape == (1, 2, 8, 7) and torch.isfinite(v).all()


def test_action_normalization_and_padding() -> None:
    cfg = dataclasses.replace(SMALL, action_dim=3, model_action_dim=5, cameras=())
    p = DefaultPolicy(cfg)
    p.action_norm.set_stats(torch.tensor([1.0, -2.0, 0.5]), torch.tensor([2.0, 0.5, 0.0]))
    # A constant (std 0) dim is left unscaled instead of dividing by zero; padded dims are N(0,1).
    assert p.action_norm.std.tolist() == [2.0, 0.5, 1.0, 1.0, 1.0]
    a = torch.tensor([[3.0, -1.0, 0.5]])
    z = p.normalize_actions(a)
    assert z.tolist() == [[1.0, 2.0, 0.0, 0.0, 0.0]]
    assert p.to_env_actions(z).tolist() == a.tolist()


def test_tokenizer_is_stable_and_bounded() -> None:
    ids = tokenize("Put the bowl, on the plate!", 256, 64)
    assert ids == tokenize("put the bowl on the plate", 256, 64)
    assert len(ids) == 6 + 5 and all(1 <= i < 256 for i in ids)
    assert tokenize("", 256, 64) == [] and len(tokenize("a b c d e", 256, 3)) == 3
    # crc32 is process-independent: pin one id so a hash change cannot go unnoticed.
    assert tokenize("bowl", 4096, 8) == [2382]


def test_checkpoint_roundtrip_is_bit_exact(policy: DefaultPolicy, tmp_path) -> None:
    policy.state_norm.set_stats(torch.arange(8.0), torch.full((8,), 3.0))
    policy.action_norm.set_stats(torch.full((7,), 0.25), torch.full((7,), 0.5))
    save_member(policy, tmp_path / "m")
    assert {p.name for p in (tmp_path / "m").iterdir()} == {"model.safetensors", "config.json"}
    loaded = load_member(tmp_path / "m")
    assert loaded.config == policy.config
    a, b = policy.state_dict(), loaded.state_dict()
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k
    rng = np.random.default_rng(5)
    obs = [make_obs(SMALL, rng) for _ in range(2)]
    x = torch.randn(2, 3, SMALL.chunk_len, SMALL.model_action_dim)
    s = torch.rand(2, 3)
    with torch.no_grad():
        assert torch.equal(
            policy.velocity(policy.encode(obs), x, s), loaded.velocity(loaded.encode(obs), x, s)
        )
        assert torch.equal(policy.to_env_actions(x), loaded.to_env_actions(x))


def test_load_member_errors(tmp_path) -> None:
    with pytest.raises(FileNotFoundError, match="config.json"):
        load_member(tmp_path)
    (tmp_path / "config.json").write_text(json.dumps({"kind": "other", "format_version": 1}))
    with pytest.raises(ValueError, match="kind"):
        load_member(tmp_path)


def test_empty_batch_and_float64_inputs(policy: DefaultPolicy) -> None:
    with torch.no_grad():
        ctx = policy.encode([])
        assert ctx.cond.shape == (0, SMALL.context_dim)
        v = policy.velocity(ctx, torch.zeros(0, 3, SMALL.chunk_len, 7), torch.zeros(0, 3))
        assert v.shape == (0, 3, SMALL.chunk_len, 7)
        ctx = policy.encode([make_obs(SMALL, np.random.default_rng(6))])
        x = torch.randn(1, 2, SMALL.chunk_len, 7, dtype=torch.float64)
        v64 = policy.velocity(ctx, x, torch.full((1, 2), 0.3, dtype=torch.float64))
        v32 = policy.velocity(ctx, x.float(), torch.full((1, 2), 0.3))
    assert v64.dtype == torch.float64
    torch.testing.assert_close(v64.float(), v32)
    with pytest.raises(ValueError, match="x must be"):
        policy.velocity(ctx, torch.zeros(1, 2, 3, 7), torch.zeros(1, 2))
    with pytest.raises(ValueError, match="s must be"):
        policy.velocity(ctx, torch.zeros(1, 2, SMALL.chunk_len, 7), torch.zeros(1))
