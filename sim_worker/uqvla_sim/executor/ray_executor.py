"""Ray executor: the same job interface, for a cluster (or a local Ray instance).

Each job is one Ray task. Ray re-runs a task whose worker process died (``max_retries``; it
does not re-run on application errors, which ``run_job`` turns into failed results anyway), on
a fresh worker process, and an ObjectRef resolves exactly once, so results keyed by job id
cannot be duplicated. Environments are cached per Ray worker process between tasks. Progress
events travel back through a ``ray.util.queue.Queue``.
"""

from __future__ import annotations

import os
import socket
import time
from collections.abc import Callable
from contextlib import contextmanager
from typing import Any

from uqvla_sim.executor.base import EventCallback, Executor, dead_worker_result
from uqvla_sim.heap import freeze_new_imports
from uqvla_sim.jobs import CallJob, EpisodeJob, JobResult, WorkerContext, run_job

RAY_OPTIONS = ("num_cpus", "num_gpus", "memory")
CONNECT_TIMEOUT_S = 5.0
# How long a local cluster's start waits for its GCS to publish its port. Ray's default is 30 s,
# which a 2-core machine running other work can pass (seen in CI: "Timed out waiting for file
# .../gcs_server_port"); the start is otherwise sound, so wait longer instead of failing.
LOCAL_GCS_PORT_WAIT_S = 120
GCS_PORT_WAIT_ENV = "RAY_gcs_server_port_wait_time_s"


def ray_options(resources: tuple[tuple[str, float], ...]) -> dict[str, Any]:
    """A job's resource request as ``.options()`` keywords; other names are custom resources."""
    opts: dict[str, Any] = {}
    for name, amount in resources:
        if name in RAY_OPTIONS:
            opts[name] = amount
        else:
            opts.setdefault("resources", {})[name] = amount
    return opts


class ClusterUnreachable(RuntimeError):
    """The Ray cluster named by the address could not be reached (one line, naming it)."""


def check_reachable(address: str, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
    """Fail in seconds, with one line naming the address, when nothing listens there.

    ``ray.init`` on a dead address otherwise retries for a minute and ends in a long trace.
    "auto" / "local" are resolved by Ray itself and not checked here.
    """
    if address in ("auto", "local"):
        return
    hostport = address.split("://", 1)[-1].rstrip("/")
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit():
        raise ValueError(
            f"executor.ray_address: expected host:port or ray://host:port, got {address!r}"
        )
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
            pass
    except OSError as exc:
        raise ClusterUnreachable(
            f"executor: the Ray cluster at {address} is unreachable ({exc.strerror or exc})"
        ) from None


@contextmanager
def local_start_patience():
    """Give a local cluster's GCS ``LOCAL_GCS_PORT_WAIT_S`` to start, unless the user set it.

    Ray reads the wait from the environment while ``ray.init`` starts the head node in this
    process; the variable is restored afterwards so nothing else sees it.
    """
    if GCS_PORT_WAIT_ENV in os.environ:
        yield
        return
    os.environ[GCS_PORT_WAIT_ENV] = str(LOCAL_GCS_PORT_WAIT_S)
    try:
        yield
    finally:
        os.environ.pop(GCS_PORT_WAIT_ENV, None)


_CONTEXT: WorkerContext | None = None  # one per Ray worker process, reused across tasks


def _ray_job(job: EpisodeJob, events: Any, job_fn: Callable[..., JobResult]) -> JobResult:
    global _CONTEXT
    if _CONTEXT is None:
        _CONTEXT = WorkerContext()

    def emit(kind: str, job_id: str, data: dict) -> None:
        if events is not None:
            events.put_nowait((kind, job_id, data))

    # Ray does not tell a task which try it is; the parent counts "started" events instead.
    try:
        return job_fn(job, _CONTEXT, emit, 1)
    finally:
        freeze_new_imports()  # a Ray worker process lives on for the next task (uqvla_sim.heap)


class RayExecutor(Executor):
    def __init__(
        self,
        num_workers: int = 2,
        *,
        address: str | None = None,
        max_retries: int = 1,
        cpus_per_job: float = 1.0,
        init_kwargs: dict | None = None,
        job_fn: Callable[..., JobResult] = run_job,
    ) -> None:
        super().__init__()
        try:
            import ray
        except ImportError as exc:  # pragma: no cover - depends on the install
            raise RuntimeError(
                "executor: 'ray' needs `pip install ray` (tested with 2.61)"
            ) from exc
        self._ray = ray
        self._owns_ray = False
        if not ray.is_initialized():
            kwargs = {"include_dashboard": False, "log_to_driver": False, **(init_kwargs or {})}
            if address is None:
                kwargs.setdefault("num_cpus", num_workers)
            else:
                check_reachable(address)
            try:
                if address is None:
                    with local_start_patience():
                        ray.init(**kwargs)
                else:
                    ray.init(address=address, **kwargs)
            except Exception as exc:  # noqa: BLE001 - one line naming the address, not a trace
                raise ClusterUnreachable(
                    f"executor: cannot connect to the Ray cluster at {address}: "
                    f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
                ) from None
            self._owns_ray = True
        from ray.util.queue import Queue

        self._events = Queue()
        self._remote = ray.remote(num_cpus=cpus_per_job, max_retries=max_retries)(_ray_job)
        self._job_fn = job_fn  # must be importable on the Ray workers (a module-level function)
        self._refs: dict[Any, str] = {}
        self._results: dict[str, JobResult] = {}
        self._starts: dict[str, list[dict]] = {}

    def _enqueue(self, job: EpisodeJob | CallJob) -> None:
        remote = self._remote
        if isinstance(job, CallJob) and job.resources:
            remote = remote.options(**ray_options(job.resources))
        ref = remote.remote(job, self._events, self._job_fn)
        self._refs[ref] = job.job_id

    def gather(self, on_event: EventCallback | None = None) -> dict[str, JobResult]:
        ray = self._ray
        emit = on_event or (lambda kind, job_id, data: None)
        pending = [r for r, job_id in self._refs.items() if job_id not in self._results]
        while pending:
            done, pending = ray.wait(pending, num_returns=1, timeout=0.2)
            self._drain_events(emit)
            for ref in done:
                job_id = self._refs[ref]
                try:
                    result = ray.get(ref)
                except Exception as exc:  # noqa: BLE001 - the worker died on every try
                    starts = self._starts.get(job_id, [])
                    deaths = [f"{s.get('worker')} died: {type(exc).__name__}" for s in starts]
                    result = dead_worker_result(self._submitted[job_id], deaths or [str(exc)])
                result.attempts = max(result.attempts, len(self._starts.get(job_id, [])))
                self._results.setdefault(job_id, result)
                if not result.ok:
                    emit("failed", job_id, {"error": result.error or {}})
        time.sleep(0.05)
        self._drain_events(emit)
        return {job_id: self._results[job_id] for job_id in self._submitted}

    def _drain_events(self, emit: EventCallback) -> None:
        while not self._events.empty():
            try:
                kind, job_id, data = self._events.get_nowait()
            except Exception:  # noqa: BLE001 - queue raced empty
                break
            if kind == "started":
                starts = self._starts.setdefault(job_id, [])
                starts.append(data)
                if len(starts) > 1:
                    emit("retry", job_id, {"reason": "worker died", "attempt": len(starts)})
                data = {**data, "attempt": len(starts)}
            emit(kind, job_id, data)

    def close(self) -> None:
        if self._owns_ray and self._ray.is_initialized():
            self._ray.shutdown()
