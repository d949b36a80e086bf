"""Episodes (per-decision scores), thresholds (calibrated / set), alarms, live event streams."""

from __future__ import annotations

import json
import re
import threading

import grpc
import numpy as np
import pytest
from server_support import act_request, auth_headers, auth_md, make_obs

from uqvla.metrics import calibrate_threshold, windowed_scores
from uqvla_client import codec
from uqvla_client.v1 import uncertainty_pb2 as pb


def _run_episode(
    stub, http, episode_id: str, task_id: str, steps: int, seed: int = 0
) -> list[pb.ActResponse]:
    rng = np.random.default_rng(seed)
    out = []
    for step in range(steps):
        req = act_request(
            make_obs(rng, task_id=task_id, episode_id=episode_id, step=step), seed=step
        )
        req.episode_key = out[0].episode_key if out else ""  # the key the opening act returned
        if step % 2:  # alternate transports: both record into the same episode
            r = http.post("/v1/act", json=codec.to_json_dict(req))
            assert r.status_code == 200, r.text
            out.append(codec.from_json_dict(r.json(), pb.ActResponse))
        else:
            out.append(stub.Act(req))
    return out


def test_decisions_recorded_and_episode_closed(http, stub):
    responses = _run_episode(stub, http, "ep-rec", "bowl", 4)
    ep = stub.GetEpisode(pb.EpisodeRequest(episode_id="ep-rec"))
    assert ep.status == "open" and ep.task_id == "bowl" and ep.ensemble_version
    assert [d.step for d in ep.decisions] == [0, 1, 2, 3]
    assert [d.vfd for d in ep.decisions] == [r.vfd for r in responses]
    closed = http.post("/v1/episodes/ep-rec/close", json={"success": True}, headers=auth_headers())
    assert (
        closed.status_code == 200
        and closed.json()["status"] == "closed"
        and closed.json()["success"]
    )
    # a closed episode takes no more decisions and cannot be closed twice
    late = act_request(
        make_obs(np.random.default_rng(1), task_id="bowl", episode_id="ep-rec", step=9)
    )
    with pytest.raises(grpc.RpcError) as info:
        stub.Act(late)
    assert info.value.code() == grpc.StatusCode.FAILED_PRECONDITION
    with pytest.raises(grpc.RpcError) as info:
        stub.CloseEpisode(
            pb.CloseEpisodeRequest(episode_id="ep-rec", success=True), metadata=auth_md()
        )
    assert info.value.code() == grpc.StatusCode.FAILED_PRECONDITION
    listed = http.get("/v1/episodes", params={"task_id": "bowl", "status": "closed"}).json()[
        "episodes"
    ]
    assert "ep-rec" in [e["episode_id"] for e in listed]
    many = stub.ListEpisodes(pb.ListEpisodesRequest(task_id="bowl", include_decisions=True))
    assert any(len(e.decisions) == 4 for e in many.episodes)


def test_calibrate_from_successful_episodes_then_alarm(http, stub):
    runs = {}
    for k, success in enumerate([True, True, True, False]):
        eid = f"cal-{k}"
        resp = _run_episode(stub, http, eid, "drawer", 3 + k, seed=10 + k)
        runs[eid] = (success, np.array([r.vfd for r in resp]))
        stub.CloseEpisode(
            pb.CloseEpisodeRequest(episode_id=eid, success=success), metadata=auth_md()
        )
    got = stub.CalibrateThresholds(
        pb.CalibrateRequest(task_id="drawer", quantile=0.9, window=2), metadata=auth_md()
    )
    [thr] = got.thresholds
    expected = calibrate_threshold([s for ok, s in runs.values() if ok], 0.9, 2)
    assert thr.threshold == pytest.approx(expected, rel=1e-12)
    assert (thr.task_id, thr.window, thr.estimator, thr.num_episodes) == ("drawer", 2, "vfd", 3)
    # a new drawer episode: each act answers the windowed score against that threshold
    resp = _run_episode(stub, http, "cal-test", "drawer", 4, seed=99)
    window = windowed_scores(np.array([r.vfd for r in resp]), 2)
    for r, w in zip(resp, window, strict=True):
        assert r.alarm.calibrated and r.alarm.threshold == thr.threshold
        assert r.alarm.windowed_score == pytest.approx(w, rel=1e-12)
        assert r.alarm.triggered == (w > thr.threshold)
    listed = http.get("/v1/thresholds", params={"task_id": "drawer"}).json()["thresholds"]
    assert listed[0]["threshold"] == pytest.approx(expected)
    # the same calibration over HTTP gives the same threshold
    body = {"task_id": "drawer", "quantile": 0.9, "window": 2}
    r = http.post("/v1/thresholds/calibrate", json=body, headers=auth_headers())
    assert r.status_code == 200 and r.json()["thresholds"][0]["threshold"] == thr.threshold


def _alarms_total(http) -> float:
    [value] = re.findall(r"^uqvla_alarms_total (\S+)$", http.get("/metrics").text, flags=re.M)
    return float(value)


def test_set_threshold_directly_triggers_alarm(http, stub, server):
    r = http.put("/v1/thresholds/mug", json={"threshold": 0.0, "window": 1}, headers=auth_headers())
    assert r.status_code == 200 and r.json()["task_id"] == "mug"
    alarms_before = _alarms_total(http)
    [resp] = _run_episode(stub, http, "alarm-ep", "mug", 1)
    assert resp.alarm.triggered and resp.alarm.windowed_score == resp.vfd
    assert stub.GetEpisode(pb.EpisodeRequest(episode_id="alarm-ep")).decisions[0].alarm
    stub.SetThreshold(pb.SetThresholdRequest(task_id="mug", threshold=1e12), metadata=auth_md())
    [resp] = _run_episode(stub, http, "quiet-ep", "mug", 1)
    assert resp.alarm.calibrated and not resp.alarm.triggered
    # one alarm more; the counter has no task_id label (client-chosen, so unbounded)
    assert _alarms_total(http) == alarms_before + 1
    # an act without an episode records nothing and has no alarm
    resp = stub.Act(act_request(make_obs(np.random.default_rng(5), task_id="mug")))
    assert not resp.alarm.calibrated


def test_watch_scores_grpc_and_sse(http, stub, server):
    got_grpc: list[pb.ScoreEvent] = []
    got_sse: list[dict] = []
    ready = threading.Barrier(3, timeout=20)

    def watch_grpc() -> None:
        with grpc.insecure_channel(server.grpc_address) as ch:
            from uqvla_client.v1 import uncertainty_pb2_grpc as pb_grpc

            stream = pb_grpc.UncertaintyServiceStub(ch).WatchScores(
                pb.WatchScoresRequest(episode_id="watched")
            )
            ready.wait()
            for ev in stream:
                got_grpc.append(ev)
                if ev.kind == "episode_closed":
                    stream.cancel()
                    return

    def watch_sse() -> None:
        with http.stream("GET", "/v1/events", params={"episode_id": "watched"}, timeout=30) as r:
            lines = r.iter_lines()
            assert next(lines) == ": connected"
            ready.wait()
            for line in lines:
                if line.startswith("data: "):
                    got_sse.append(json.loads(line[6:]))
                    if got_sse[-1]["kind"] == "episode_closed":
                        return

    threads = [threading.Thread(target=watch_grpc), threading.Thread(target=watch_sse)]
    for t in threads:
        t.start()
    ready.wait()
    import time

    time.sleep(0.3)  # the gRPC stream subscribes once its first message is requested
    _run_episode(stub, http, "other-ep", "bowl", 1)  # filtered out
    resp = _run_episode(stub, http, "watched", "bowl", 2)
    stub.CloseEpisode(
        pb.CloseEpisodeRequest(episode_id="watched", success=False), metadata=auth_md()
    )
    for t in threads:
        t.join(20)
    for events in (
        [(e.kind, e.step, e.vfd) for e in got_grpc],
        [(e["kind"], int(e["step"]), e["vfd"]) for e in got_sse],
    ):
        assert events == [
            ("decision", 0, resp[0].vfd),
            ("decision", 1, resp[1].vfd),
            ("episode_closed", 0, 0.0),
        ]


def test_ids_with_slashes_route_over_http(http, stub):
    """Task ids look like "tabletop/lift_red_cube": path parameters must keep their slashes."""
    task, episode = "tabletop/lift_red_cube", "tabletop/lift_red_cube/ep-3"
    r = http.put(
        "/v1/thresholds/" + task, json={"threshold": 1e12, "window": 1}, headers=auth_headers()
    )
    assert r.status_code == 200 and r.json()["task_id"] == task
    _run_episode(stub, http, episode, task, 2)
    got = http.get("/v1/episodes/" + episode)
    assert got.status_code == 200 and got.json()["task_id"] == task
    assert len(got.json()["decisions"]) == 2
    closed = http.post(
        f"/v1/episodes/{episode}/close", json={"success": True}, headers=auth_headers()
    )
    assert closed.status_code == 200 and closed.json()["status"] == "closed"
    assert stub.GetEpisode(pb.EpisodeRequest(episode_id=episode)).status == "closed"


@pytest.mark.parametrize(
    ("method", "path", "base"),
    [
        ("POST", "/v1/thresholds/calibrate", {"task_id": "checks", "quantile": 0.9}),
        ("PUT", "/v1/thresholds/checks", {"threshold": 0.5}),
    ],
)
@pytest.mark.parametrize(
    ("extra", "field"), [({"window": -1}, "window"), ({"estimator": "nope"}, "estimator")]
)
def test_calibrate_and_set_check_window_and_estimator_alike(http, method, path, base, extra, field):
    r = http.request(method, path, json={**base, **extra}, headers=auth_headers())
    assert r.status_code == 400, r.text
    assert r.json()["error"]["field"] == field
