"""Fixtures for the server tests: a tiny random ensemble, real servers on loopback port 0."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import grpc
import httpx
import numpy as np
import pytest
from tiny_support import TINY

from uqvla.ensemble import make_random_ensemble, save_ensemble
from uqvla.server.launch import ServerHandle, serve_in_thread
from uqvla.server.settings import ServerSettings
from uqvla_client import codec
from uqvla_client.types import Observation
from uqvla_client.v1 import uncertainty_pb2 as pb
from uqvla_client.v1 import uncertainty_pb2_grpc as pb_grpc

TOKEN = "test-token"
CAMERAS = ("agentview", "wrist")


def tiny_settings(**overrides) -> ServerSettings:
    base = dict(
        http_port=0,
        grpc_port=0,
        token=TOKEN,
        num_samples=2,
        num_steps=4,
        max_batch=8,
        max_wait_ms=2.0,
        log_json=False,
        torch_threads=1,  # 2 shared cores: OpenMP spinning with 2 threads is ~30x slower
    )
    base.update(overrides)
    return ServerSettings(**base)


def make_obs(rng: np.random.Generator, **kw) -> Observation:
    return Observation(
        state=rng.normal(size=8).astype(np.float32),
        instruction=kw.pop("instruction", "put the bowl on the plate"),
        images={c: rng.integers(0, 256, (16, 16, 3), dtype=np.uint8) for c in CAMERAS},
        **kw,
    )


def act_request(obs: Observation, seed: int | None = 7, **opts) -> pb.ActRequest:
    options = pb.SamplingOptions(**opts)
    if seed is not None:
        options.seed, options.has_seed = seed, True
    return pb.ActRequest(observation=codec.observation_to_pb(obs), options=options)


def auth_headers(token: str = TOKEN) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


def auth_md(token: str = TOKEN) -> tuple[tuple[str, str], ...]:
    return (("authorization", f"Bearer {token}"),)


@pytest.fixture(scope="session")
def tiny_ensemble():
    return make_random_ensemble(2, TINY, seed=0)


@pytest.fixture(scope="session")
def ensemble_dirs(tmp_path_factory, tiny_ensemble) -> dict[str, Path]:
    """Two saved versions of the tiny ensemble (v1, v2) for reload and restart tests."""
    root = tmp_path_factory.mktemp("ensembles")
    v1, v2 = root / "v1", root / "v2"
    save_ensemble(tiny_ensemble.members, v1, version="v1")
    save_ensemble(make_random_ensemble(2, TINY, seed=1).members, v2, version="v2")
    return {"v1": v1, "v2": v2}


@pytest.fixture(scope="module")
def server(tiny_ensemble) -> Iterator[ServerHandle]:
    handle = serve_in_thread(tiny_settings(), ensemble=tiny_ensemble)
    yield handle
    handle.stop()


@pytest.fixture(scope="module")
def http(server) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=server.http_url, timeout=30.0) as client:
        yield client


@pytest.fixture(scope="module")
def stub(server) -> Iterator[pb_grpc.UncertaintyServiceStub]:
    channel = grpc.insecure_channel(server.grpc_address)
    yield pb_grpc.UncertaintyServiceStub(channel)
    channel.close()
