"""Ensemble directories: manifest format, kind registry, round trips, random ensembles."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from uqvla.ensemble import (
    Ensemble,
    load_ensemble,
    make_random_ensemble,
    register_member_kind,
    save_ensemble,
)
from uqvla.policies.default import DefaultPolicy, DefaultPolicyConfig, load_member, save_member
from uqvla_client.types import Observation

TINY = DefaultPolicyConfig(
    chunk_len=6, cameras=("wrist",), image_size=(16, 16), context_dim=16, hidden_dim=32,
    num_blocks=1, cnn_channels=(4,), vocab_size=64,
)  # fmt: skip


def test_random_ensemble_members_differ_and_are_seeded() -> None:
    torch.manual_seed(123)
    before = torch.rand(1)
    torch.manual_seed(123)
    ens = make_random_ensemble(3, TINY, seed=7)
    assert torch.equal(torch.rand(1), before)  # global RNG untouched
    assert len(ens) == 3 and ens.spec == ens.members[0].spec and ens.path is None
    w = [m.in_proj.weight for m in ens.members]
    assert not torch.equal(w[0], w[1]) and not torch.equal(w[1], w[2])
    again = make_random_ensemble(3, TINY, seed=7)
    assert all(
        torch.equal(a.in_proj.weight, b.in_proj.weight)
        for a, b in zip(ens.members, again.members, strict=True)
    )
    other = make_random_ensemble(3, TINY, seed=8)
    assert not torch.equal(other.members[0].in_proj.weight, w[0])


def test_default_random_ensemble_uses_default_config() -> None:
    ens = make_random_ensemble()
    assert len(ens) == 2 and ens.spec.chunk_len == 50 and ens.spec.cameras == ("agentview", "wrist")


def test_save_load_roundtrip(tmp_path) -> None:
    ens = make_random_ensemble(2, TINY, seed=1)
    save_ensemble(ens.members, tmp_path / "ens", version="v42")
    manifest = json.loads((tmp_path / "ens" / "ensemble.json").read_text())
    assert manifest == {
        "version": "v42",
        "members": [
            {"kind": "uqvla.default", "path": "member_0"},
            {"kind": "uqvla.default", "path": "member_1"},
        ],
    }
    loaded = load_ensemble(tmp_path / "ens")
    assert loaded.version == "v42" and loaded.path == str(tmp_path / "ens")
    obs = [
        Observation(
            state=np.ones(8), instruction="go", images={"wrist": np.zeros((16, 16, 3), np.uint8)}
        )
    ]
    x, s = torch.randn(1, 2, 6, 7), torch.rand(1, 2)
    with torch.no_grad():
        for a, b in zip(ens.members, loaded.members, strict=True):
            assert torch.equal(a.velocity(a.encode(obs), x, s), b.velocity(b.encode(obs), x, s))


def test_manifest_errors(tmp_path) -> None:
    with pytest.raises(FileNotFoundError, match="ensemble.json"):
        load_ensemble(tmp_path)
    (tmp_path / "ensemble.json").write_text(json.dumps({"version": "x", "members": []}))
    with pytest.raises(ValueError, match="non-empty"):
        load_ensemble(tmp_path)
    (tmp_path / "ensemble.json").write_text(
        json.dumps({"version": "x", "members": [{"kind": "nope", "path": "m"}]})
    )
    with pytest.raises(ValueError, match="unknown member kind 'nope'"):
        load_ensemble(tmp_path)


def test_custom_kind_registry(tmp_path) -> None:
    seen = []

    def loader(path):
        seen.append(path)
        return load_member(path)

    member = DefaultPolicy(TINY)
    member.spec = dataclasses.replace(member.spec, kind="test.custom")
    register_member_kind("test.custom", loader, save_member)
    save_ensemble([member, member], tmp_path, version="c")
    ens = load_ensemble(tmp_path)
    assert seen == [tmp_path / "member_0", tmp_path / "member_1"] and len(ens) == 2


def test_incompatible_members_rejected() -> None:
    a = DefaultPolicy(TINY)
    b = DefaultPolicy(dataclasses.replace(TINY, chunk_len=7))
    with pytest.raises(ValueError, match="chunk_len"):
        Ensemble(members=[a, b], version="bad")
