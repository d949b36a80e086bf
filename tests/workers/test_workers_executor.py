"""Executors: results keyed by job id, a worker killed mid-job is retried once elsewhere."""

from __future__ import annotations

import os
import signal
import time

import pytest
from workers_support import CAMERA_SIZE, closed_port, first_task_id, grpc_url, service

from uqvla_client import connect
from uqvla_client.exit_codes import ExitCode
from uqvla_client.retry import RetryPolicy
from uqvla_sim.executor import LocalProcessExecutor, make_executor
from uqvla_sim.jobs import EpisodeJob
from uqvla_sim.runner import RunnerConfig

_ = service


def _job(job_id: str, service_url: str, init_state: int, max_steps: int = 24) -> EpisodeJob:
    return EpisodeJob(
        job_id=job_id,
        mode="evaluate",
        task_id=first_task_id(),
        init_state_id=init_state,
        service=service_url,
        camera_size=CAMERA_SIZE,
        runner=RunnerConfig(execute_steps=2, max_steps=max_steps, seed=init_state),
    )


class Killer:
    """Event callback that SIGKILLs the worker running ``victim`` at its first decision(s)."""

    def __init__(self, victim: str, times: int = 1) -> None:
        self.victim, self.times = victim, times
        self.pids: dict[str, list[int]] = {}
        self.killed: list[int] = []
        self.events: list[tuple[str, str]] = []

    def __call__(self, kind: str, job_id: str, data: dict) -> None:
        self.events.append((kind, job_id))
        if kind == "started":
            self.pids.setdefault(job_id, []).append(int(data["pid"]))
        if kind == "decision" and job_id == self.victim and len(self.killed) < self.times:
            pid = self.pids[job_id][-1]
            if pid not in self.killed:
                self.killed.append(pid)
                os.kill(pid, signal.SIGKILL)


def _check_retried_once(results, killer: Killer, service_handle) -> None:
    assert set(results) == {"victim", "bystander"}  # one result per job id, no extras
    victim, bystander = results["victim"], results["bystander"]
    assert victim.ok and victim.attempts == 2, victim.error
    assert bystander.ok and bystander.attempts == 1
    killed_pid = killer.killed[0]
    assert not victim.worker.endswith(f":{killed_pid}")  # the retry ran in another process
    assert killer.events.count(("finished", "victim")) == 1  # no duplicate completion
    assert victim.record.steps == 24 and len(victim.record.decisions) == 12
    with connect(grpc_url(service_handle)) as client:
        assert client.get_episode(victim.record.episode_id)["status"] == "closed"


@pytest.mark.sim
@pytest.mark.slow
def test_local_worker_killed_mid_job_is_retried_once_elsewhere(service) -> None:
    killer = Killer("victim")
    url = grpc_url(service)
    with LocalProcessExecutor(2, max_retries=1) as ex:
        results = ex.run([_job("victim", url, 0), _job("bystander", url, 1)], on_event=killer)
    assert len(killer.killed) == 1
    _check_retried_once(results, killer, service)


@pytest.mark.sim
@pytest.mark.slow
def test_local_job_fails_with_a_record_once_its_retries_are_spent(service) -> None:
    # max_retries=0 keeps this fast (no replacement worker); the budget check is the same one
    # that let the job above run twice.
    killer = Killer("victim")
    with LocalProcessExecutor(1, max_retries=0) as ex:
        results = ex.run([_job("victim", grpc_url(service), 2, max_steps=16)], on_event=killer)
    result = results["victim"]
    assert len(killer.killed) == 1, (killer.events, result)
    assert result.status == "failed" and result.attempts == 1
    assert result.error["code"] == "WORKER_DIED"
    assert f"pid {killer.killed[0]}" in result.error["message"] and "-9" in result.error["message"]


def hanging_job(job, ctx, emit, attempt):  # a worker wedged inside a job (top level: picklable)
    emit("started", job.job_id, {"pid": os.getpid(), "attempt": attempt})
    time.sleep(3600)


def test_local_job_over_its_time_limit_is_killed_retried_then_failed() -> None:
    job = EpisodeJob("hang", "collect", "tabletop/any", 0, dataset_root="/nonexistent")
    killer = Killer("none")
    with LocalProcessExecutor(1, max_retries=1, job_timeout_s=1.0, job_fn=hanging_job) as ex:
        results = ex.run([job], on_event=killer)
    assert results["hang"].error["code"] == "WORKER_DIED" and results["hang"].attempts == 2
    assert len(set(killer.pids["hang"])) == 2  # the retry ran in a fresh process


@pytest.mark.sim
def test_local_unavailable_service_fails_the_job_with_a_clear_record() -> None:
    job = EpisodeJob(
        job_id="down",
        mode="evaluate",
        task_id=first_task_id(),
        init_state_id=0,
        service=f"http://127.0.0.1:{closed_port()}",
        camera_size=CAMERA_SIZE,
        runner=RunnerConfig(retry=RetryPolicy(max_attempts=2, initial_backoff=0.05)),
    )
    with LocalProcessExecutor(1) as ex:
        results = ex.run([job])
    assert results["down"].status == "failed" and results["down"].error["code"] == "UNAVAILABLE"
    assert "unavailable after 2 attempts" in results["down"].error["message"]


@pytest.mark.sim
@pytest.mark.slow
def test_ray_worker_killed_mid_job_is_retried_once_elsewhere(service) -> None:
    pytest.importorskip("ray")
    killer = Killer("victim")
    url = grpc_url(service)
    with make_executor("ray", 2, init_kwargs={"num_cpus": 2}) as ex:
        results = ex.run([_job("victim", url, 0), _job("bystander", url, 1)], on_event=killer)
    assert len(killer.killed) == 1
    _check_retried_once(results, killer, service)


def test_ray_cluster_unreachable_is_one_line_naming_the_address() -> None:
    pytest.importorskip("ray")
    from uqvla_sim.executor.ray_executor import ClusterUnreachable

    address = f"127.0.0.1:{closed_port()}"
    start = time.monotonic()
    with pytest.raises(ClusterUnreachable) as info:
        make_executor("ray", 1, address=address)
    message = str(info.value)
    assert address in message and "unreachable" in message and "\n" not in message
    assert time.monotonic() - start < 30  # no minute of Ray's own reconnect attempts


def test_a_local_ray_start_gives_the_gcs_longer_than_rays_30_s(monkeypatch) -> None:
    # CI once saw a local start fail at Ray's default 30 s wait for the GCS port on a busy
    # 2-core machine. ray.init is replaced only to read what Ray's head start would see.
    ray = pytest.importorskip("ray")
    import inspect

    import ray._private.node as ray_node

    from uqvla_sim.executor import ray_executor

    env = ray_executor.GCS_PORT_WAIT_ENV
    assert env in inspect.getsource(ray_node)  # the name this Ray reads the wait from
    monkeypatch.delenv(env, raising=False)
    seen: list[str | None] = []

    def init(**kwargs):
        seen.append(os.environ.get(env))
        raise TimeoutError("Timed out waiting for file gcs_server_port")

    monkeypatch.setattr(ray, "is_initialized", lambda: False)
    monkeypatch.setattr(ray, "init", init)
    with pytest.raises(ray_executor.ClusterUnreachable, match="Timed out waiting"):
        make_executor("ray", 1)
    assert seen == [str(ray_executor.LOCAL_GCS_PORT_WAIT_S)]
    assert env not in os.environ  # restored: nothing after the start sees it

    monkeypatch.setenv(env, "7")  # an operator's own setting wins
    with pytest.raises(ray_executor.ClusterUnreachable):
        make_executor("ray", 1)
    assert seen[-1] == "7"


def test_uqvla_run_with_an_unreachable_ray_cluster_prints_one_line(tmp_path) -> None:
    import subprocess
    import sys

    import yaml

    address = f"ray://127.0.0.1:{closed_port()}"
    config = {
        "name": "unreachable",
        "target_tasks": ["tabletop/lift_red_cube", "tabletop/lift_can"],
        "arms": [{"name": "random", "strategy": "random"}],
        "executor": {"kind": "ray", "ray_address": address},
    }
    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump(config))
    cmd = [sys.executable, "-m", "uqvla.cli", "run", str(path), "--out", str(tmp_path / "out")]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == ExitCode.UNREACHABLE, done.stderr[-2000:]
    lines = [line for line in done.stderr.splitlines() if "Ray cluster" in line]
    assert lines == [
        f"uqvla run: executor: the Ray cluster at {address} is unreachable (Connection refused)"
    ], done.stderr[-2000:]
    assert "Traceback" not in done.stderr
