"""ChunkBroker: execute the first n actions of each chunk, then re-plan (real gRPC stub server,
whose chunk k has actions[i] = [k, i])."""

from __future__ import annotations

import numpy as np
import pytest

from uqvla_client import ChunkBroker, GrpcClient, Policy


@pytest.fixture
def client(stub_grpc):
    with GrpcClient(stub_grpc) as c:
        yield c


def test_executes_first_n_then_replans(client, stub_service, make_obs) -> None:
    broker = ChunkBroker(client, execute_first=3)
    assert isinstance(broker, Policy)
    outs = [broker.infer(make_obs(step=t)) for t in range(7)]
    got = np.stack([o["actions"] for o in outs])
    # chunks 0, 1, 2; positions 0..2 of each (the 4th action of a chunk is never executed)
    np.testing.assert_array_equal(got, [[0, 0], [0, 1], [0, 2], [1, 0], [1, 1], [1, 2], [2, 0]])
    assert [o["replanned"] for o in outs] == [True, False, False, True, False, False, True]
    assert [o["chunk_index"] for o in outs] == [0, 1, 2, 0, 1, 2, 0]
    assert stub_service.calls["Act"] == 3 and broker.num_plans == 3
    # re-planning used the observation current at that step
    assert [r.observation.step for _, r, _ in stub_service.requests] == [0, 3, 6]
    assert broker.last_result.vfd == 2.5 and outs[-1]["vfd"] == 2.5
    assert outs[3]["alarm"].triggered and not outs[0]["alarm"].triggered


def test_execute_first_larger_than_chunk_runs_the_whole_chunk(client, make_obs) -> None:
    broker = ChunkBroker(client, execute_first=10)
    outs = [broker.infer(make_obs()) for _ in range(5)]
    assert [int(o["actions"][0]) for o in outs] == [0, 0, 0, 0, 1]


def test_seed_sequence_and_reset(client, stub_service, make_obs) -> None:
    broker = ChunkBroker(client, execute_first=1, seed=100, estimators=("gu",))
    for _ in range(3):
        broker.infer(make_obs(episode_id="ep"))
    broker.reset()
    assert broker.last_result is None and broker.num_plans == 0
    broker.infer(make_obs(episode_id="ep"))
    seeds = [r.options.seed for _, r, _ in stub_service.requests]
    assert seeds == [100, 101, 102, 100]
    assert all(list(r.options.estimators) == ["gu"] for _, r, _ in stub_service.requests)


def test_returned_action_is_a_copy(client, make_obs) -> None:
    broker = ChunkBroker(client, execute_first=2)
    first = broker.infer(make_obs())
    first["actions"][:] = -1
    assert broker.infer(make_obs())["actions"].tolist() == [0.0, 1.0]


def test_bad_execute_first() -> None:
    with pytest.raises(ValueError, match="execute_first"):
        ChunkBroker(object(), execute_first=0)
