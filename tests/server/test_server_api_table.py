"""The proto is the API table (issue 15): routes, access and retry safety are read from the
method options, and every front end, the OpenAPI document and the SDK agree with it."""

from __future__ import annotations

import inspect
import re

import pytest

from uqvla.server import services as services_module
from uqvla.server.grpc_server import MUTATING
from uqvla.server.services import Services
from uqvla_client import calls
from uqvla_client.api import AsyncApi, SyncApi
from uqvla_client.rpc_table import RPCS, SERVICE


def test_every_unary_rpc_is_in_the_table_with_a_route() -> None:
    unary = {m.name for m in SERVICE.methods if not m.server_streaming}
    assert set(RPCS) == unary
    for spec in RPCS.values():
        assert spec.http_method in ("GET", "POST", "PUT") and spec.http_path.startswith("/v1/")
        assert spec.summary, spec.name


def test_token_rules_are_the_ones_the_server_always_had() -> None:
    # the hand-kept MUTATING set before the table, plus SelectQueries (token when committing)
    assert {
        "RegisterPool",
        "MarkQueryRecorded",
        "CalibrateThresholds",
        "SetThreshold",
        "Reload",
        "SelectQueries",
    } == MUTATING
    assert not RPCS["SelectQueries"].token_required(RPCS["SelectQueries"].request_type())
    assert RPCS["SelectQueries"].token_required(RPCS["SelectQueries"].request_type(commit=True))
    assert not RPCS["CloseEpisode"].needs_token  # its write key or the token: the service checks


def test_openapi_routes_are_the_table(http) -> None:
    doc = http.get("/openapi.json").json()
    ops = {
        op["operationId"]: (method.upper(), path)
        for path, item in doc["paths"].items()
        for method, op in item.items()
    }
    for spec in RPCS.values():
        assert ops[spec.name] == (spec.http_method, spec.http_path), spec.name
        path_params = set(re.findall(r"\{(\w+)\}", spec.http_path))
        assert path_params == set(spec.path_params)


def test_every_rpc_is_answered_by_a_service_method(server) -> None:
    for name in RPCS:
        assert callable(server.services.rpc(name))


def test_services_refuse_to_start_when_an_rpc_has_no_method(server, monkeypatch) -> None:
    s = server.services
    # a name no real RPC takes (an Echo RPC added to try the API table must not break this)
    monkeypatch.setattr(services_module, "RPCS", {**RPCS, "Unanswered": RPCS["Act"]})
    with pytest.raises(RuntimeError, match="Unanswered"):
        Services(s.settings, s.models, s.engine, s.store, s.bus, s.metrics)


def test_sync_and_async_sdk_share_one_method_set() -> None:
    public = [n for n in vars(SyncApi.__mro__[1]) if not n.startswith("_")]
    assert len(public) == len(RPCS)  # one SDK method per unary RPC (WatchScores is `watch`)
    for name in public:
        sync, coro = getattr(SyncApi, name), getattr(AsyncApi, name)
        assert inspect.iscoroutinefunction(coro), name
        assert inspect.signature(sync) == inspect.signature(coro), name


def test_sdk_retry_safety_comes_from_the_idempotency_levels() -> None:
    assert calls.get_pool("p").idempotent and calls.set_threshold("t", 1.0, 1, "").idempotent
    assert not calls.reload(None).idempotent and not calls.close_episode("e", True, "").idempotent
    assert calls.get_pool("a/b c").http_path == "/v1/pools/a%2Fb%20c"
    listed = calls.list_episodes(None, "open", True)
    assert listed.http_query == {"task_id": "", "status": "open", "include_decisions": "true"}
