"""Logs and metrics of a real server (issue 17): request ids on both transports, the sampled
INFO access log, JSON logs without uvicorn's ANSI copy, plain logs with the addresses, one
label scheme for both transports, bounded labels, process metrics."""

from __future__ import annotations

import io
import json
import logging
import re
import time

import grpc
import httpx
import numpy as np
import pytest
from server_support import act_request, make_obs, tiny_settings

from uqvla.server import logs
from uqvla.server.access_log import AccessLog
from uqvla.server.launch import serve_in_thread
from uqvla.server.metrics import code_of_http_status
from uqvla_client import codec
from uqvla_client.v1 import uncertainty_pb2 as pb
from uqvla_client.v1 import uncertainty_pb2_grpc as pb_grpc


class _Capture(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.INFO)
        self.records: list[logging.LogRecord] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(record)

    def access(self) -> list[dict]:
        return [logs.extras(r) for r in self.records if r.name == "uqvla.server.access"]


@pytest.fixture(scope="module")
def logged_server(tiny_ensemble):
    """A server logging every request (sample 1.0) into a handler the tests read."""
    capture = _Capture()
    access = logging.getLogger("uqvla.server.access")
    access.addHandler(capture)
    old_level = access.level
    access.setLevel(logging.INFO)
    handle = serve_in_thread(tiny_settings(access_log_sample=1.0), ensemble=tiny_ensemble)
    try:
        yield handle, capture
    finally:
        handle.stop()
        access.removeHandler(capture)
        access.setLevel(old_level)


def _logged(capture: _Capture, ids, timeout_s: float = 10.0) -> dict[str, dict]:
    """The access entries by request id, once all of ``ids`` are there: the server writes an
    entry when its handler has finished, which can be just after the client has its answer
    (an aborted gRPC call's status goes out first), so a loaded machine may need a moment."""
    deadline = time.monotonic() + timeout_s
    while True:
        by_id = {e["request_id"]: e for e in capture.access()}
        if all(i in by_id for i in ids) or time.monotonic() > deadline:
            return by_id
        time.sleep(0.02)


def _act_json(seed: int = 0) -> str:
    req = act_request(make_obs(np.random.default_rng(seed)))
    return json.dumps(codec.to_json_dict(req))


def test_http_request_id_is_echoed_or_made_and_logged(logged_server) -> None:
    handle, capture = logged_server
    h = {"content-type": "application/json"}
    with httpx.Client(base_url=handle.http_url, timeout=30) as c:
        mine = c.post("/v1/act", content=_act_json(), headers={**h, "x-request-id": "robot-7.1"})
        made = c.post("/v1/act", content=_act_json(), headers=h)
        odd = c.get("/v1/model", headers={"x-request-id": "x" * 200})  # too long: replaced
        bad = c.post("/v1/act", content="{}", headers=h)
    assert mine.status_code == 200 and mine.headers["x-request-id"] == "robot-7.1"
    assert re.fullmatch(r"[0-9a-f]{32}", made.headers["x-request-id"])
    assert re.fullmatch(r"[0-9a-f]{32}", odd.headers["x-request-id"])
    assert bad.status_code == 400 and bad.headers["x-request-id"]
    ids = [r.headers["x-request-id"] for r in (mine, made, odd, bad)]
    by_id = _logged(capture, ids)
    assert by_id["robot-7.1"]["rpc"] == "Act" and by_id["robot-7.1"]["code"] == "OK"
    assert by_id["robot-7.1"]["transport"] == "http" and by_id["robot-7.1"]["ms"] > 0
    assert by_id[made.headers["x-request-id"]]["rpc"] == "Act"
    assert by_id[odd.headers["x-request-id"]]["rpc"] == "GetModelInfo"
    assert by_id[bad.headers["x-request-id"]]["code"] == "INVALID_ARGUMENT"


def test_grpc_request_id_in_initial_metadata_and_logged(logged_server) -> None:
    handle, capture = logged_server
    req = act_request(make_obs(np.random.default_rng(1)))
    with grpc.insecure_channel(handle.grpc_address) as ch:
        stub = pb_grpc.UncertaintyServiceStub(ch)
        _, call = stub.Act.with_call(req, metadata=(("x-request-id", "grpc-1"),))
        assert dict(call.initial_metadata())["x-request-id"] == "grpc-1"
        _, call = stub.Act.with_call(req)
        made = dict(call.initial_metadata())["x-request-id"]
        with pytest.raises(grpc.RpcError) as err:
            stub.GetEpisode(pb.EpisodeRequest(episode_id="no-such-episode"))
        failed = dict(err.value.initial_metadata())["x-request-id"]
    by_id = _logged(capture, ("grpc-1", made, failed))
    assert by_id["grpc-1"] == {**by_id["grpc-1"], "transport": "grpc", "rpc": "Act", "code": "OK"}
    assert re.fullmatch(r"[0-9a-f]{32}", made) and by_id[made]["rpc"] == "Act"
    assert by_id[failed]["code"] == "NOT_FOUND" and by_id[failed]["rpc"] == "GetEpisode"


def test_one_label_scheme_across_transports_and_process_metrics(logged_server) -> None:
    handle, _ = logged_server
    with httpx.Client(base_url=handle.http_url, timeout=30) as c:
        h = {"content-type": "application/json"}
        c.post("/v1/act", content=_act_json(), headers=h)
        c.post("/v1/act", content="{}", headers=h)
        c.get("/v1/no-such-path")
        with grpc.insecure_channel(handle.grpc_address) as ch:
            stub = pb_grpc.UncertaintyServiceStub(ch)
            stub.Act(act_request(make_obs(np.random.default_rng(2))))
            with pytest.raises(grpc.RpcError):
                stub.Act(pb.ActRequest())
        text = c.get("/metrics").text
    series = re.findall(r"^uqvla_requests_total\{(.*)\} ", text, flags=re.M)
    labels = [dict(re.findall(r'(\w+)="([^"]*)"', s)) for s in series]
    for t in ("http", "grpc"):
        assert {"transport": t, "rpc": "Act", "code": "OK"} in labels
        assert {"transport": t, "rpc": "Act", "code": "INVALID_ARGUMENT"} in labels
    assert {"transport": "http", "rpc": "unmatched", "code": "NOT_FOUND"} in labels
    grpc_codes = {c.name for c in grpc.StatusCode}
    assert all(lab["code"] in grpc_codes for lab in labels), labels
    assert not any(lab["rpc"].startswith("/") for lab in labels), labels  # no paths
    assert not any(lab["rpc"] == "Metrics" for lab in labels)  # scrapes are not traffic
    assert "uqvla_alarms_total " in text and "uqvla_alarms_total{" not in text
    for name in ("process_cpu_seconds_total", "process_resident_memory_bytes", "python_info"):
        assert re.search(rf"^{name}(\{{.*\}})? ", text, flags=re.M), name


def test_http_status_maps_to_the_grpc_code_of_the_error_table() -> None:
    assert [code_of_http_status(s) for s in (200, 204, 304)] == ["OK"] * 3
    assert code_of_http_status(400) == code_of_http_status(413) == "INVALID_ARGUMENT"
    assert code_of_http_status(401) == "UNAUTHENTICATED"
    assert code_of_http_status(429) == "RESOURCE_EXHAUSTED"
    assert code_of_http_status(405) == "UNIMPLEMENTED"
    assert code_of_http_status(503) == "UNAVAILABLE"
    assert code_of_http_status(418) == "UNKNOWN"


def test_access_log_samples_ok_requests_and_keeps_every_error() -> None:
    capture = _Capture()
    access = logging.getLogger("uqvla.server.access")
    access.addHandler(capture)
    old_level = access.level
    access.setLevel(logging.INFO)
    try:
        draws = iter([0.05, 0.5, 0.09, 0.95] * 5)  # 2 of every 4 below 0.1
        sampled = AccessLog(0.1, draw=lambda: next(draws))
        for i in range(8):
            sampled.record("http", "Act", "OK", 0.001, f"ok-{i}")
        sampled.record("grpc", "Act", "INVALID_ARGUMENT", 0.001, "err")
        AccessLog(0.0).record("grpc", "Act", "OK", 0.001, "never")
        AccessLog(0.0).record("grpc", "Act", "INTERNAL", 0.001, "always")
    finally:
        access.removeHandler(capture)
        access.setLevel(old_level)
    ids = [e["request_id"] for e in capture.access()]
    assert ids == ["ok-0", "ok-2", "ok-4", "ok-6", "err", "always"]


def _formatted(json_logs: bool, name: str, msg: str, **extra) -> str:
    stream = io.StringIO()
    handler = logging.StreamHandler(stream)
    logs.configure(json_logs=json_logs)  # installs the formatter on a root handler
    handler.setFormatter(logging.getLogger().handlers[0].formatter)
    record = logging.getLogger(name).makeRecord(name, logging.INFO, "f", 1, msg, (), None)
    record.__dict__.update(extra)
    handler.emit(record)
    return stream.getvalue()


def test_json_logs_drop_uvicorns_ansi_copy_and_plain_logs_keep_the_fields() -> None:
    root = logging.getLogger()
    saved = (root.handlers[:], root.level)
    try:
        colored = "\x1b[32mINFO\x1b[0m: Started"
        line = _formatted(True, "uvicorn.error", "Started", color_message=colored)
        entry = json.loads(line)
        assert entry["msg"] == "Started" and "color_message" not in entry
        assert "\x1b" not in line
        addresses = {"http": "http://127.0.0.1:8000", "grpc": "127.0.0.1:50051"}
        plain = _formatted(False, "uqvla.server", "uqvla serving", **addresses)
        assert "uqvla serving" in plain
        assert "http=http://127.0.0.1:8000" in plain and "grpc=127.0.0.1:50051" in plain
        plain = _formatted(False, "uvicorn.error", "Started", color_message=colored)
        assert "\x1b" not in plain
    finally:
        root.handlers[:] = saved[0]
        root.setLevel(saved[1])
