"""Shared fixtures for the sim-worker tests: a real local inference service on loopback.

Imported by the test modules (pytest puts this folder on sys.path); not a test module itself.
"""

from __future__ import annotations

import socket
from collections.abc import Iterator
from pathlib import Path

import pytest

CAMERA_SIZE = 64  # small renders keep the robosuite tests fast on 2 CPU cores
CHUNK_LEN = 8


@pytest.fixture(scope="module")
def service(tmp_path_factory) -> Iterator:
    """serve_in_thread over an untrained 2-member ensemble saved to a temp folder."""
    from uqvla.ensemble import make_random_ensemble, save_ensemble
    from uqvla.policies.default import DefaultPolicyConfig
    from uqvla.server.launch import serve_in_thread
    from uqvla.server.settings import ServerSettings

    config = DefaultPolicyConfig(
        chunk_len=CHUNK_LEN,
        image_size=(CAMERA_SIZE, CAMERA_SIZE),
        feature_dim=14,
        context_dim=32,
        cnn_channels=(8, 16),
        hidden_dim=64,
        num_blocks=1,
    )
    path = Path(tmp_path_factory.mktemp("ensemble")) / "ens"
    ensemble = make_random_ensemble(2, config=config, seed=0)
    save_ensemble(ensemble.members, path, version="random-test")
    settings = ServerSettings(
        ensemble_dir=path, http_port=0, grpc_port=0, num_samples=2, num_steps=4, log_json=False
    )
    handle = serve_in_thread(settings)
    try:
        yield handle
    finally:
        handle.stop()


def grpc_url(handle) -> str:
    return f"grpc://{handle.grpc_address}"


def closed_port() -> int:
    """A loopback port nothing listens on (bound, then released)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def first_task_id() -> str:
    from uqvla_sim.envs import list_tasks

    return list_tasks("tabletop", "target")[0].task_id
