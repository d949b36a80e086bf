"""The client SDK (uqvla_client.connect) against the real servers: same numbers over both
transports, errors arrive as ServiceError naming the field."""

from __future__ import annotations

import numpy as np
import pytest
from server_support import TOKEN, make_obs

from uqvla_client import ServiceError, connect


@pytest.fixture(scope="module")
def clients(server):
    with (
        connect(server.http_url, token=TOKEN) as h,
        connect(f"grpc://{server.grpc_address}", token=TOKEN) as g,
    ):
        yield h, g


def test_sdk_act_parity_and_pool_flow(clients):
    h, g = clients
    rng = np.random.default_rng(0)
    obs = make_obs(rng)
    a, b = h.act(obs, seed=3, estimators=("gu",)), g.act(obs, seed=3, estimators=("gu",))
    np.testing.assert_array_equal(a.actions, b.actions)
    assert a.vfd == b.vfd and a.scores == b.scores and set(a.scores) == {"vfd", "gu"}
    assert h.model_info()["num_members"] == g.model_info()["num_members"] == 2
    assert h.health() and g.health()
    cands = [
        {
            "candidate_id": f"{t}{i}",
            "task_id": t,
            "observation": make_obs(rng),
            "init_state_id": str(i),
        }
        for t in ("x", "y")
        for i in range(2)
    ]
    g.register_pool("sdk-pool", cands)
    sel_h = h.select_queries("sdk-pool", 2, tau=1.0, seed=1, commit=False)
    sel_g = g.select_queries("sdk-pool", 2, tau=1.0, seed=1, commit=False)
    assert [q["candidate_id"] for q in sel_h["queries"]] == [
        q["candidate_id"] for q in sel_g["queries"]
    ]


def test_sdk_errors_name_the_field(clients):
    for client in clients:
        bad = make_obs(np.random.default_rng(1))
        bad.state = np.full(8, np.nan, np.float32)
        with pytest.raises(ServiceError) as info:
            client.act(bad, seed=0)
        assert info.value.code == "INVALID_ARGUMENT" and info.value.field == "observation.state"
        with pytest.raises(ServiceError) as info:
            client.select_queries("no-such-pool", 1)
        assert info.value.code == "NOT_FOUND" and info.value.field == "pool_id"
