"""Engine behaviour through the real servers: batching, option groups, queue bound, deadlines,
no ensemble loaded; settings and CLI parsing."""

from __future__ import annotations

import asyncio
import threading

import grpc
import httpx
import numpy as np
import pytest
from pydantic import ValidationError
from server_support import act_request, make_obs, tiny_settings

from uqvla.cli import build_parser, settings_from_args
from uqvla.scoring import score_batch
from uqvla.server.engine import Engine, ScoreOptions
from uqvla.server.errors import QueueFull
from uqvla.server.launch import serve_in_thread
from uqvla.server.models import ModelManager
from uqvla.server.settings import ServerSettings
from uqvla_client import codec
from uqvla_client.v1 import uncertainty_pb2 as pb
from uqvla_client.v1 import uncertainty_pb2_grpc as pb_grpc


class GatedScore:
    """The real score_batch, held at a gate so tests control when a batch finishes."""

    def __init__(self) -> None:
        self.gate = threading.Event()
        self.entered = threading.Event()
        self.batch_sizes: list[int] = []

    def __call__(self, members, observations, seeds, **kw):
        self.batch_sizes.append(len(observations))
        self.entered.set()
        self.gate.wait(30)
        return score_batch(members, observations, seeds, **kw)


def _engine(ensemble, score_fn=score_batch, **kw) -> Engine:
    models = ModelManager()
    models.install(ensemble)
    return Engine(models, score_fn=score_fn, **kw)


def test_concurrent_requests_share_a_batch_and_match_solo_results(tiny_ensemble):
    rng = np.random.default_rng(0)
    observations = [make_obs(rng) for _ in range(6)]
    opts = ScoreOptions(num_samples=2, num_steps=4)
    gated = GatedScore()

    async def main():
        engine = _engine(tiny_ensemble, gated, max_batch=8, max_wait_ms=50)
        await engine.start()
        gated.gate.set()
        results = await asyncio.gather(
            *(engine.submit([o], [i], opts, 30) for i, o in enumerate(observations))
        )
        await engine.stop()
        return results

    results = asyncio.run(main())
    assert gated.batch_sizes == [6] and {r.batch_size for r in results} == {6}
    solo = score_batch(tiny_ensemble.members, observations[2:3], [2], num_samples=2, num_steps=4)
    assert results[2].scores[0]["vfd"] == pytest.approx(float(solo.scores["vfd"][0]), rel=1e-5)
    np.testing.assert_allclose(results[2].actions[0], solo.actions[0].numpy(), rtol=1e-4, atol=1e-5)


def test_incompatible_options_never_share_a_pass(tiny_ensemble):
    rng = np.random.default_rng(1)
    a, b = ScoreOptions(num_samples=2, num_steps=4), ScoreOptions(num_samples=3, num_steps=4)
    gated = GatedScore()
    gated.gate.set()

    async def main():
        engine = _engine(tiny_ensemble, gated, max_batch=8, max_wait_ms=50)
        await engine.start()
        jobs = [engine.submit([make_obs(rng)], [i], a if i % 2 else b, 30) for i in range(6)]
        results = await asyncio.gather(*jobs)
        await engine.stop()
        return results

    results = asyncio.run(main())
    assert sorted(gated.batch_sizes) == [3, 3]
    assert all(r.batch_size == 3 for r in results)


def test_a_pass_group_never_shares_a_pass_with_other_requests(tiny_ensemble):
    """Pool scoring's group: equal options, yet its chunk is a pass of its own."""
    rng = np.random.default_rng(2)
    opts = ScoreOptions(num_samples=2, num_steps=4)
    gated = GatedScore()
    gated.gate.set()

    async def main():
        engine = _engine(tiny_ensemble, gated, max_batch=8, max_wait_ms=50)
        await engine.start()
        pool = engine.submit([make_obs(rng) for _ in range(3)], [0, 1, 2], opts, 30, group="pool")
        acts = [engine.submit([make_obs(rng)], [10 + i], opts, 30) for i in range(2)]
        results = await asyncio.gather(pool, *acts)
        await engine.stop()
        return results

    results = asyncio.run(main())
    assert sorted(gated.batch_sizes) == [2, 3]
    assert [r.batch_size for r in results] == [3, 2, 2]


def test_max_batch_splits_and_queue_bound_rejects(tiny_ensemble):
    gated = GatedScore()
    opts = ScoreOptions(num_samples=2, num_steps=4)
    rng = np.random.default_rng(2)

    async def main():
        engine = _engine(tiny_ensemble, gated, max_batch=2, max_wait_ms=1, max_queue=5)
        await engine.start()
        first = asyncio.create_task(engine.submit([make_obs(rng)], [0], opts, 30))
        while not gated.entered.is_set():
            await asyncio.sleep(0.005)
        queued = [
            asyncio.create_task(engine.submit([make_obs(rng)], [i], opts, 30)) for i in range(5)
        ]
        await asyncio.sleep(0.01)
        with pytest.raises(QueueFull) as info:
            await engine.submit([make_obs(rng)], [9], opts, 30)
        assert info.value.retry_after == 1.0
        gated.gate.set()
        await asyncio.gather(first, *queued)
        await engine.stop()

    asyncio.run(main())
    assert gated.batch_sizes == [1, 2, 2, 1]


def test_queue_full_and_deadline_over_the_wire(tiny_ensemble):
    gated = GatedScore()
    settings = tiny_settings(max_queue=1, max_batch=1, max_wait_ms=0)
    with serve_in_thread(settings, ensemble=tiny_ensemble, score_fn=gated) as h:
        req = act_request(make_obs(np.random.default_rng(3)))
        body = codec.to_json_dict(req)
        with grpc.insecure_channel(h.grpc_address) as ch:
            stub = pb_grpc.UncertaintyServiceStub(ch)
            running = stub.Act.future(req)  # occupies the worker
            assert gated.entered.wait(10)
            # deadline while queued (gRPC deadline and HTTP X-Request-Timeout)
            with pytest.raises(grpc.RpcError) as info:
                stub.Act(req, timeout=0.3)
            assert info.value.code() == grpc.StatusCode.DEADLINE_EXCEEDED
            r = httpx.post(
                h.http_url + "/v1/act", json=body, headers={"X-Request-Timeout": "0.3"}, timeout=10
            )
            assert r.status_code == 504 and r.json()["error"]["code"] == "DEADLINE_EXCEEDED"
            queued = stub.Act.future(req)  # fills the queue (max_queue = 1)
            deadline = 50
            while h.services.engine.queue_depth < 1 and deadline:
                threading.Event().wait(0.02)
                deadline -= 1
            r = httpx.post(h.http_url + "/v1/act", json=body, timeout=10)
            assert r.status_code == 429 and r.headers["Retry-After"] == "1"
            assert r.json()["error"]["code"] == "RESOURCE_EXHAUSTED"
            with pytest.raises(grpc.RpcError) as info:
                stub.Act(req, timeout=10)
            assert info.value.code() == grpc.StatusCode.RESOURCE_EXHAUSTED
            assert dict(info.value.trailing_metadata())["retry-after"] == "1.0"
            gated.gate.set()
            assert running.result(timeout=30).vfd > 0 and queued.result(timeout=30).vfd > 0
            assert stub.Act(req, timeout=30).vfd > 0


def test_no_ensemble_loaded_is_a_failed_precondition():
    with serve_in_thread(tiny_settings()) as h:
        assert httpx.get(h.http_url + "/readyz").status_code == 503
        assert httpx.get(h.http_url + "/healthz").status_code == 200
        r = httpx.post(
            h.http_url + "/v1/act",
            json=codec.to_json_dict(act_request(make_obs(np.random.default_rng(0)))),
        )
        assert r.status_code == 409 and r.json()["error"]["code"] == "FAILED_PRECONDITION"
        with grpc.insecure_channel(h.grpc_address) as ch:
            with pytest.raises(grpc.RpcError) as info:
                pb_grpc.UncertaintyServiceStub(ch).GetModelInfo(pb.GetModelInfoRequest())
            assert info.value.code() == grpc.StatusCode.FAILED_PRECONDITION


def test_settings_refuse_open_bind_without_token():
    with pytest.raises(ValidationError, match="not loopback"):
        ServerSettings(host="0.0.0.0")
    assert ServerSettings(host="0.0.0.0", token="t").token == "t"
    assert ServerSettings(host="0.0.0.0", allow_insecure_bind=True).host == "0.0.0.0"
    assert ServerSettings(host="::1").host == "::1"
    with pytest.raises(ValidationError):
        ServerSettings(max_batch=0)
    s = ServerSettings()
    with pytest.raises(ValidationError):
        s.max_batch = 3  # frozen


def test_cli_flags_and_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("UQVLA_TOKEN", "from-env")
    monkeypatch.setenv("UQVLA_MAX_QUEUE", "7")
    args = build_parser().parse_args(
        [
            "serve",
            "--ensemble",
            str(tmp_path),
            "--http-port",
            "0",
            "--grpc-port",
            "0",
            "--max-batch",
            "4",
            "--db",
            str(tmp_path / "d.sqlite"),
        ]
    )
    s = settings_from_args(args)
    assert (s.ensemble_dir, s.http_port, s.max_batch, s.max_queue, s.token) == (
        tmp_path,
        0,
        4,
        7,
        "from-env",
    )
    assert s.db_path == tmp_path / "d.sqlite" and s.host == "127.0.0.1"
    args = build_parser().parse_args(["serve", "--no-ensemble", "--db", ":memory:"])
    s = settings_from_args(args)
    assert s.ensemble_dir is None and s.db_path is None
