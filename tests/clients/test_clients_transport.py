"""Transport behaviour against tiny real servers: retries, Retry-After, deadlines, tokens,
error fields and streams, identical over HTTP and gRPC, sync and async."""

from __future__ import annotations

import asyncio
import socket
import time

import numpy as np
import pytest
from clients_support import Failure

from uqvla_client import (
    AsyncGrpcClient,
    AsyncHttpClient,
    GrpcClient,
    HttpClient,
    RetryPolicy,
    ServiceError,
    connect,
    connect_async,
)
from uqvla_client.v1 import uncertainty_pb2 as pb

FAST = RetryPolicy(max_attempts=4, initial_backoff=0.01, max_backoff=0.05)


@pytest.fixture(params=["http", "grpc"])
def url(request) -> str:
    if request.param == "http":
        return request.getfixturevalue("stub_http")
    return "grpc://" + request.getfixturevalue("stub_grpc")


def test_connect_picks_the_transport(url) -> None:
    with connect(url, retry=FAST) as client:
        assert isinstance(client, HttpClient if url.startswith("http") else GrpcClient)
    with pytest.raises(ValueError, match="url: scheme"):
        connect("ws://127.0.0.1:1")
    with pytest.raises(ValueError, match="url: missing host"):
        connect("grpc://")


def test_act_and_bearer_token(url, stub_service, make_obs) -> None:
    with connect(url, token="s3cret", retry=FAST) as client:
        result = client.act(make_obs(), seed=5)
        assert client.health() is True
    assert result.actions.shape == (4, 2) and result.actions.dtype == np.float32
    assert result.seed == 5 and result.ensemble_version == "stub-v1"
    rpc, request, auth = stub_service.requests[0]
    assert rpc == "Act" and auth == "Bearer s3cret"
    assert request.options.seed == 5 and request.options.has_seed


def test_unavailable_is_retried_for_idempotent_calls(url, stub_service) -> None:
    stub_service.fail_next("GetModelInfo", Failure("UNAVAILABLE"), Failure("UNAVAILABLE"))
    with connect(url, retry=FAST) as client:
        assert client.model_info()["ensemble_version"] == "stub-v1"
    assert stub_service.calls["GetModelInfo"] == 3


def test_unavailable_gives_up_after_max_attempts(url, stub_service) -> None:
    stub_service.fail_next("GetModelInfo", *[Failure("UNAVAILABLE", "down")] * 5)
    with connect(url, retry=FAST) as client, pytest.raises(ServiceError) as info:
        client.model_info()
    assert info.value.code == "UNAVAILABLE" and info.value.message == "down"
    assert stub_service.calls["GetModelInfo"] == FAST.max_attempts


def test_committing_select_is_not_retried_but_a_dry_run_is(url, stub_service) -> None:
    stub_service.fail_next("SelectQueries", Failure("UNAVAILABLE"))
    with connect(url, retry=FAST) as client:
        with pytest.raises(ServiceError, match="UNAVAILABLE"):
            client.select_queries("pool", 2, commit=True)
        assert stub_service.calls["SelectQueries"] == 1
        stub_service.fail_next("SelectQueries", Failure("UNAVAILABLE"))
        out = client.select_queries("pool", 2, commit=False)
    assert len(out["queries"]) == 2 and stub_service.calls["SelectQueries"] == 3


def test_episode_tied_act_without_seed_is_not_retried(url, stub_service, make_obs) -> None:
    stub_service.fail_next("Act", Failure("UNAVAILABLE"))
    with connect(url, retry=FAST) as client:
        with pytest.raises(ServiceError):
            client.act(make_obs(episode_id="ep"))
        assert stub_service.calls["Act"] == 1
        stub_service.fail_next("Act", Failure("UNAVAILABLE"))
        client.act(make_obs(episode_id="ep"), seed=1)  # a replay is the same decision
    assert stub_service.calls["Act"] == 3


def test_shed_request_waits_for_retry_after_even_when_not_idempotent(url, stub_service) -> None:
    stub_service.fail_next(
        "RegisterPool", Failure("RESOURCE_EXHAUSTED", "queue full", retry_after=0.3)
    )
    with connect(url, retry=FAST) as client:
        start = time.monotonic()
        info = client.register_pool("p", [])
        elapsed = time.monotonic() - start
    assert info["pool_id"] == "p" and stub_service.calls["RegisterPool"] == 2
    assert elapsed >= 0.3  # waited what the server asked, not the 10 ms backoff


def test_resource_exhausted_without_hint_is_final(url, stub_service) -> None:
    stub_service.fail_next("GetModelInfo", Failure("RESOURCE_EXHAUSTED", "too big"))
    with connect(url, retry=FAST) as client, pytest.raises(ServiceError) as info:
        client.model_info()
    assert info.value.code == "RESOURCE_EXHAUSTED" and info.value.retry_after is None
    assert stub_service.calls["GetModelInfo"] == 1


def test_error_field_and_message_match_across_transports(url, stub_service, make_obs) -> None:
    stub_service.fail_next(
        "Act", Failure("INVALID_ARGUMENT", "state has NaN", field="observation.state")
    )
    with connect(url, retry=FAST) as client, pytest.raises(ServiceError) as info:
        client.act(make_obs())
    err = info.value
    assert (err.code, err.field, err.message) == (
        "INVALID_ARGUMENT",
        "observation.state",
        "state has NaN",
    )


def test_deadline_is_enforced(url, stub_service) -> None:
    stub_service.delays["GetModelInfo"] = 1.5
    with connect(url, retry=FAST) as client:
        start = time.monotonic()
        with pytest.raises(ServiceError) as info:
            client.model_info(timeout=0.3)
        elapsed = time.monotonic() - start
    assert info.value.code == "DEADLINE_EXCEEDED" and elapsed < 1.2


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("scheme", ["http", "grpc"])
def test_refused_connection_is_unavailable_after_retries(scheme) -> None:
    policy = RetryPolicy(max_attempts=3, initial_backoff=0.05, max_backoff=0.05, jitter=0.0)
    with connect(f"{scheme}://127.0.0.1:{_closed_port()}", retry=policy, timeout=5.0) as client:
        start = time.monotonic()
        with pytest.raises(ServiceError) as info:
            client.model_info()
        elapsed = time.monotonic() - start
        assert client.health() is False
    assert info.value.code == "UNAVAILABLE"
    assert elapsed >= 0.1  # two 50 ms backoffs happened


def _events() -> list[pb.ScoreEvent]:
    return [
        pb.ScoreEvent(kind="decision", episode_id="e", step=i, vfd=0.1 * i, scores={"vfd": 0.1 * i})
        for i in range(3)
    ] + [pb.ScoreEvent(kind="episode_closed", episode_id="e")]


def test_watch_yields_native_dicts(url, stub_service) -> None:
    stub_service.events = _events()
    with connect(url, retry=FAST) as client:
        events = list(client.watch(episode_id="e", timeout=5.0))
    assert [e["kind"] for e in events] == ["decision"] * 3 + ["episode_closed"]
    assert [e["step"] for e in events] == [0, 1, 2, 0]
    assert events[2]["scores"] == {"vfd": pytest.approx(0.2)}


def test_async_clients_retry_and_watch(url, stub_service, make_obs) -> None:
    stub_service.events = _events()
    stub_service.fail_next("GetModelInfo", Failure("UNAVAILABLE"))

    async def main():
        client = connect_async(url, token="t", retry=FAST)
        assert isinstance(client, AsyncHttpClient if url.startswith("http") else AsyncGrpcClient)
        async with client:
            info = await client.model_info()
            result = await client.act(make_obs(), seed=3)
            healthy = await client.health()
            events = [e async for e in client.watch(timeout=5.0)]
            with pytest.raises(ServiceError) as err:
                stub_service.fail_next("SelectQueries", Failure("UNAVAILABLE"))
                await client.select_queries("p", 1)
        return info, result, healthy, events, err.value

    info, result, healthy, events, err = asyncio.run(main())
    assert info["chunk_len"] == 4 and stub_service.calls["GetModelInfo"] == 2
    assert result.seed == 3 and healthy is True
    assert len(events) == 4 and err.code == "UNAVAILABLE"
    assert stub_service.requests[-1][2] == "Bearer t"
