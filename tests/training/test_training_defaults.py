"""The embedded default ensemble: built locally, cached, loadable and servable."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from uqvla import defaults
from uqvla.ensemble import load_ensemble
from uqvla.training.synthetic import TASKS, render
from uqvla_client.types import Observation


def _obs(size: int = 128) -> Observation:
    state = np.array([0.1, -0.1, 0.2, 0, 0, 0, 0.04, -0.04], np.float32)
    feats = np.array([0.1, 0.1, 0.02, -0.1, 0.2, 0.02], np.float32)
    return Observation(
        state=state,
        instruction=TASKS[0],
        images={c: render(state, feats, c, (size, size)) for c in ("agentview", "wrist")},
    )


@pytest.fixture(scope="module")
def tiny_default(tmp_path_factory):
    path = tmp_path_factory.mktemp("def") / "ens"
    return defaults.build_default_ensemble(
        path, steps=5, num_episodes=4, episode_len=20, progress=False
    )


def test_build_default_ensemble_writes_a_servable_ensemble(tiny_default) -> None:
    ens = load_ensemble(tiny_default)
    assert len(ens) == 2 and ens.version == defaults.default_version(0)
    assert ens.spec.cameras == ("agentview", "wrist") and ens.spec.chunk_len == 50
    assert ens.spec.feature_dim == 0 and ens.spec.state_dim == 8
    x = torch.randn(1, 3, 50, 7)
    s = torch.full((1, 3), 0.5)
    with torch.no_grad():
        v = [m.velocity(m.encode([_obs()]), x, s) for m in ens.members]
    assert v[0].shape == x.shape and not torch.equal(v[0], v[1])  # members differ


def test_ensure_default_ensemble_caches(tmp_path, monkeypatch, tiny_default) -> None:
    monkeypatch.setenv("UQVLA_CACHE", str(tmp_path / "cache"))
    calls = []

    def fake_build(path, seed=0, progress=True):
        # Reuse the prebuilt tiny ensemble instead of a minute of training.
        import shutil

        calls.append(path)
        shutil.copytree(tiny_default, path, dirs_exist_ok=True)
        return path

    monkeypatch.setattr(defaults, "build_default_ensemble", fake_build)
    first = defaults.ensure_default_ensemble()
    assert first == tmp_path / "cache" / "default-ensemble" and len(calls) == 1
    assert defaults.ensure_default_ensemble() == first and len(calls) == 1  # cached
    assert load_ensemble(first).version == defaults.default_version(0)
    # A manifest from an older recipe is rebuilt.
    manifest = first / "ensemble.json"
    manifest.write_text(json.dumps({**json.loads(manifest.read_text()), "version": "old"}))
    assert defaults.ensure_default_ensemble() == first and len(calls) == 2
    assert load_ensemble(first).version == defaults.default_version(0)
    assert not [p for p in (tmp_path / "cache").iterdir() if p.name.startswith(".default")]


def test_cache_dir_default(monkeypatch) -> None:
    monkeypatch.delenv("UQVLA_CACHE", raising=False)
    assert defaults.cache_dir().parts[-2:] == (".cache", "uqvla")
