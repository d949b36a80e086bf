"""Jobs: one episode each, described by a picklable spec, run by any executor's worker.

A worker keeps a :class:`WorkerContext` between jobs so environments (slow to build: robosuite
compiles the MuJoCo model) and service connections are reused. ``run_job`` never raises: every
outcome, failures included, comes back as a :class:`JobResult` keyed by the job id.
"""

from __future__ import annotations

import importlib
import os
import socket
import time
import traceback
import uuid
from collections import OrderedDict
from collections.abc import Callable, Collection
from dataclasses import dataclass, field
from typing import Any, Protocol

from uqvla_sim.runner import (
    MODES,
    EpisodeRecord,
    PolicyEpisode,
    RunnerConfig,
    ServiceUnavailable,
    call_service,
    collect_demonstration,
    run_policy_episode,
    run_policy_episodes,
    safe_id,
)

EventSink = Callable[[str, str, dict], None]  # (kind, job_id, data)
# A cached robosuite env with its offscreen renderer holds ~0.5 GB; a worker that has seen
# every task of a suite would otherwise keep them all (12 envs measured at 5.8 GB per worker).
MAX_CACHED_ENVS = 6
# Envs built without a GL context (low-dim policies never render) hold ~68 MB each (9 tabletop
# envs: +730 MB RSS), so they get their own, larger budget: with K lockstep slots a worker
# steps up to K instances of one task, and under the rendering envs' budget the bench's K = 4
# rollouts rebuilt an env for 13 of their 48 episodes after round 0.
MAX_CACHED_LOWDIM_ENVS = 24


def env_renders(key: tuple) -> bool:
    """Whether the env of a cache key (`WorkerContext.env_key`) has a GL context."""
    return bool(key[3])


def cache_limit(key: tuple, max_envs: int, max_lowdim_envs: int) -> int:
    """How many envs of `key`'s kind (rendering or not) a worker's cache keeps."""
    return max_envs if env_renders(key) else max_lowdim_envs


class SharedQueue(Protocol):
    def take(self, n: int) -> list[tuple[EpisodeJob, int]]: ...

    def done(self, result: JobResult) -> None: ...


@dataclass(frozen=True)
class EpisodeJob:
    job_id: str
    mode: str  # "evaluate" | "calibrate" | "collect"
    task_id: str
    init_state_id: int
    service: str = ""  # "grpc://host:port" (default transport) or "http://host:port"
    token: str | None = None
    runner: RunnerConfig = field(default_factory=RunnerConfig)
    camera_size: int = 128
    env_kwargs: tuple[tuple[str, Any], ...] = ()
    # collect mode
    expert_seed: int = 0
    expert_attempts: int = 3  # an expert failure is retried with a fresh seed, then reported
    dataset_root: str = ""
    keep_failed: bool = False  # write the episode even if the expert did not succeed
    allow_mixed_suites: bool = False  # let this suite's episodes join another suite's dataset
    query_id: str = ""
    query_index: int = -1

    def __post_init__(self) -> None:
        if not self.job_id:
            raise ValueError("job_id: must be non-empty")
        if self.mode not in MODES:
            raise ValueError(f"mode: {self.mode!r} not one of {MODES}")
        if self.mode != "collect" and not self.service:
            raise ValueError(f"service: required for mode {self.mode!r} (e.g. grpc://host:port)")
        if self.mode == "collect" and not self.dataset_root:
            raise ValueError("dataset_root: required for mode 'collect'")
        if self.expert_attempts < 1:
            raise ValueError("expert_attempts: must be >= 1")


@dataclass(frozen=True)
class EpisodeBatchJob:
    """Several episodes for one worker; the result's ``value`` is {episode job id: JobResult},
    one per episode, failures included.

    Rollouts: ``slots`` environments stepped in lockstep. The slots' act calls go to the
    service together, so its engine scores them in one pass; each episode keeps its own seeds,
    so its numbers equal a one-at-a-time run.

    Demonstrations (every episode a "collect" job into one dataset): simulated one after
    another, then published with one append. An append costs ~1 s whatever its size (LeRobot
    reopens the dataset's metadata) and appends to one dataset are serialised across workers,
    so one append per demonstration made collection wait on the lock. Appends stay
    idempotent per demo id, so a retried batch publishes only what is missing.
    """

    job_id: str
    episodes: tuple[EpisodeJob, ...]
    slots: int = 1
    # Rollouts of the local executor's shared queue (``submit_lockstep``): free slots also take
    # episodes from that queue once ``episodes`` are used up (``WorkerContext.queue``), and each
    # episode's result goes back the moment it ends. Elsewhere (no queue) a plain batch.
    refill: bool = False

    def __post_init__(self) -> None:
        if not self.job_id:
            raise ValueError("job_id: must be non-empty")
        if self.slots < 1:
            raise ValueError(f"slots: must be >= 1, got {self.slots}")
        if not self.episodes:
            raise ValueError("episodes: at least one episode is required")
        if self.refill and self.collects:
            raise ValueError("refill: only rollouts take episodes from a shared queue")
        first = self.episodes[0]
        for e in self.episodes:
            if (e.mode == "collect") != self.collects:
                raise ValueError(
                    f"episodes: {e.job_id} is a {e.mode!r} job; a batch is all rollouts or all "
                    "demonstrations"
                )
            if self.collects and e.dataset_root != first.dataset_root:
                raise ValueError("episodes: every demonstration of a batch must use one dataset")
            if (e.service, e.token) != (first.service, first.token):
                raise ValueError("episodes: every episode of a batch must use the same service")

    @property
    def collects(self) -> bool:
        return self.episodes[0].mode == "collect"

    @property
    def task_id(self) -> str:
        return self.episodes[0].task_id


@dataclass(frozen=True)
class CallJob:
    """A job that calls a function by import path: ``target`` is "package.module:function".

    The executors run it like an episode (the same retries, the same one-result-per-id rule),
    which lets the controller put CPU- or GPU-heavy work such as member training on the same
    workers or cluster. The function is imported in the worker when the job runs, so
    ``uqvla_sim`` never imports the caller's package itself. It is called as
    ``fn(**kwargs, attempt=attempt)`` and returns a picklable value (``JobResult.value``).
    ``resources`` is what a cluster executor reserves per job, e.g. (("num_gpus", 1.0),).
    """

    job_id: str
    target: str
    kwargs: dict[str, Any] = field(default_factory=dict)
    resources: tuple[tuple[str, float], ...] = ()
    task_id: str = ""  # only for results and progress lines

    def __post_init__(self) -> None:
        if not self.job_id:
            raise ValueError("job_id: must be non-empty")
        module, _, name = self.target.partition(":")
        if not module or not name:
            raise ValueError(f"target: expected 'package.module:function', got {self.target!r}")


def call_target(target: str) -> Callable[..., Any]:
    module, _, name = target.partition(":")
    return getattr(importlib.import_module(module), name)


@dataclass
class JobResult:
    job_id: str
    status: str  # "ok" | "failed"
    task_id: str = ""
    attempts: int = 1  # worker attempts, a retry after a dead worker included
    worker: str = ""  # "host:pid" of the worker that produced this result
    record: EpisodeRecord | None = None
    episode_index: int | None = None  # collect: index of the published demonstration
    error: dict[str, str] | None = None  # {"type", "code", "message"}
    wall_s: float = 0.0
    value: Any = None  # a CallJob's return value

    @property
    def ok(self) -> bool:
        return self.status == "ok"


def worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


class WorkerContext:
    """Per-worker caches: environments by task and camera size, clients by address."""

    def __init__(
        self,
        make_env: Callable[..., Any] | None = None,
        max_envs: int = MAX_CACHED_ENVS,
        max_lowdim_envs: int = MAX_CACHED_LOWDIM_ENVS,
    ) -> None:
        if max_envs < 1:
            raise ValueError("max_envs: must be >= 1")
        if max_lowdim_envs < 1:
            raise ValueError("max_lowdim_envs: must be >= 1")
        self._make_env = make_env  # None: uqvla_sim.envs.make_env (imported lazily)
        self.max_envs = max_envs  # envs with a GL context
        self.max_lowdim_envs = max_lowdim_envs  # envs without one
        self._envs: OrderedDict[tuple, Any] = OrderedDict()  # least recently used first
        self._clients: dict[tuple, Any] = {}
        # Seconds the last ``env`` call spent building (0.0: served from the cache); episodes
        # record it as ``env_build_s``, so a study's manifests show what cache misses cost.
        self.last_build_s = 0.0
        self.last_key: tuple = ()
        # The executor's shared queue of rollouts, where the worker has one (local processes):
        # ``take(n)`` -> up to n (EpisodeJob, attempt) pairs; ``done(result)`` -> one episode's
        # result, sent as soon as it ends.
        self.queue: SharedQueue | None = None

    @staticmethod
    def needs_render(job: Any) -> bool:
        """Jobs of a low-dim policy (runner.render False) never render: their envs are built
        without a GL context. Jobs without a runner (pool renders) always render."""
        runner = getattr(job, "runner", None)
        return True if runner is None else bool(runner.render)

    @classmethod
    def env_key(cls, job: EpisodeJob, instance: int = 0) -> tuple:
        return (job.task_id, job.camera_size, job.env_kwargs, cls.needs_render(job)) + (
            (instance,) if instance else ()
        )

    def env(self, job: EpisodeJob, keep: Collection[tuple] = ()):
        """A cached env for the job's task, not one of ``keep``; its key is ``last_key``.

        ``keep``: keys of envs other lockstep slots are stepping right now. The job gets the
        first instance of its task's env that is not among them (building a further instance
        only when all are in use), so a slot refilling with a task takes whichever instance is
        free: instances are not tied to slot numbers, which rebuilt an env whenever a task
        came back on another slot. Envs in ``keep`` are never evicted, even when they are the
        least recently *fetched* (an env fetched at a long episode's start stays in use until
        it ends); the cache then holds more than its budget for a while.
        """
        instance = 0
        while self.env_key(job, instance) in keep:
            instance += 1
        key = self.last_key = self.env_key(job, instance)
        self.last_build_s = 0.0
        if key in self._envs:
            self._envs.move_to_end(key)
            return self._envs[key]
        # Each kind (with or without a GL context) within its own budget, least recently
        # fetched first.
        kind = env_renders(key)
        same_kind = [k for k in self._envs if env_renders(k) == kind]
        evictable = [k for k in same_kind if k not in keep]
        limit = cache_limit(key, self.max_envs, self.max_lowdim_envs)
        while len(same_kind) >= limit and evictable:
            evicted = evictable.pop(0)
            same_kind.remove(evicted)
            self._envs.pop(evicted).close()
        make_env = self._make_env
        if make_env is None:
            from uqvla_sim.envs import make_env  # robosuite is imported only in workers
        start = time.perf_counter()
        self._envs[key] = make_env(
            job.task_id,
            camera_size=job.camera_size,
            render=self.needs_render(job),
            **dict(job.env_kwargs),
        )
        self.last_build_s = time.perf_counter() - start
        return self._envs[key]

    def client(self, job: EpisodeJob):
        """A connection to the job's service, probed once (with backoff) when first opened.

        The probe makes an unreachable service fail the job before the (slow) env is built.
        """
        runner = job.runner
        key = (job.service, job.token, runner.retry, runner.call_timeout_s)
        if key not in self._clients:
            from uqvla_client import connect

            # the client's retries are the only ones (call_service does not retry again)
            client = connect(
                job.service, token=job.token, timeout=runner.call_timeout_s, retry=runner.retry
            )
            try:
                call_service(client.model_info, "model_info", job.runner.retry, where=job.service)
            except BaseException:
                client.close()
                raise
            self._clients[key] = client
        return self._clients[key]

    def close(self) -> None:
        for env in self._envs.values():
            env.close()
        for client in self._clients.values():
            client.close()
        self._envs.clear()
        self._clients.clear()


def run_job(
    job: EpisodeJob | EpisodeBatchJob | CallJob,
    ctx: WorkerContext,
    emit: EventSink | None = None,
    attempt: int = 1,
) -> JobResult:
    """Run one job to a JobResult (never raises for a job-level failure)."""
    emit = emit or (lambda kind, job_id, data: None)
    start = time.perf_counter()
    emit("started", job.job_id, {"worker": worker_name(), "pid": os.getpid(), "attempt": attempt})
    try:
        if isinstance(job, CallJob):
            value = call_target(job.target)(**job.kwargs, attempt=attempt)
            result = JobResult(job.job_id, "ok", value=value)
        elif isinstance(job, EpisodeBatchJob) and job.collects:
            result = JobResult(job.job_id, "ok", value=_run_collect_batch(job, ctx, emit, attempt))
        elif isinstance(job, EpisodeBatchJob):
            result = JobResult(job.job_id, "ok", value=_run_batch(job, ctx, emit, attempt))
        elif job.mode == "collect":
            result = _run_collect(job, ctx, emit)
        else:
            client = ctx.client(job)
            env = ctx.env(job)
            build_s = ctx.last_build_s
            record = run_policy_episode(
                env,
                client,
                init_state_id=job.init_state_id,
                config=job.runner,
                mode=job.mode,
                episode_id=safe_id(f"{job.job_id}-a{attempt}-{uuid.uuid4().hex[:8]}"),
                service_address=job.service,
                on_decision=lambda d: emit("decision", job.job_id, {"step": d.step, "vfd": d.vfd}),
            )
            record.env_build_s = build_s
            result = JobResult(job.job_id, "ok", record=record)
    except ServiceUnavailable as exc:
        result = _failed(job, "UNAVAILABLE", exc)
    except Exception as exc:  # noqa: BLE001 - a job failure is data, not a crash
        result = _failed(job, getattr(exc, "code", "") or "INTERNAL", exc)
    result.task_id = job.task_id
    result.attempts = attempt
    result.worker = worker_name()
    result.wall_s = time.perf_counter() - start
    emit("finished", job.job_id, {"status": result.status})
    return result


def _run_batch(
    batch: EpisodeBatchJob, ctx: WorkerContext, emit: EventSink, attempt: int
) -> dict[str, JobResult]:
    # every slot's env must stay open
    ctx.max_envs = max(ctx.max_envs, batch.slots)
    ctx.max_lowdim_envs = max(ctx.max_lowdim_envs, batch.slots)
    client = ctx.client(batch.episodes[0])
    episodes = [(job, attempt) for job in batch.episodes]  # grows with the shared queue's
    started: dict[int, float] = {}
    build_s: dict[int, float] = {}
    in_use: dict[int, tuple] = {}  # slot -> key of the env its episode steps
    results: dict[str, JobResult] = {}
    shared = ctx.queue if batch.refill else None

    def start(i: int) -> Callable[[int], PolicyEpisode]:
        job, tries = episodes[i]

        def make(slot: int) -> PolicyEpisode:
            started[i] = time.perf_counter()
            keep = {k for s, k in in_use.items() if s != slot}
            env = ctx.env(job, keep=keep)
            build_s[i] = ctx.last_build_s
            in_use[slot] = ctx.last_key
            return PolicyEpisode(
                env,
                job.init_state_id,
                job.runner,
                job.mode,
                safe_id(f"{job.job_id}-a{tries}-{uuid.uuid4().hex[:8]}"),
                job.service,
            )

        return make

    def more(n: int) -> list[Callable[[int], PolicyEpisode]]:
        # the executor hands out only rollouts for this batch's service (its ``_fits``)
        taken = shared.take(n) if shared is not None else []
        episodes.extend(taken)
        return [start(i) for i in range(len(episodes) - len(taken), len(episodes))]

    def on_decision(i: int, d) -> None:
        emit("decision", batch.job_id, {"episode": episodes[i][0].job_id, "step": d.step})

    def on_done(i: int, outcome: EpisodeRecord | BaseException) -> None:
        job, tries = episodes[i]
        if isinstance(outcome, BaseException):
            code = "UNAVAILABLE" if isinstance(outcome, ServiceUnavailable) else None
            result = _failed(job, code or getattr(outcome, "code", "") or "INTERNAL", outcome)
        else:
            outcome.env_build_s = build_s.get(i, 0.0)
            result = JobResult(job.job_id, "ok", record=outcome)
        result.task_id, result.attempts, result.worker = job.task_id, tries, worker_name()
        result.wall_s = time.perf_counter() - started.get(i, time.perf_counter())
        results[job.job_id] = result
        if shared is not None:  # the executor stores it now: a later death cannot lose it
            shared.done(result)  # before the event: whoever hears "finished" has the result
            emit("finished", job.job_id, {"status": result.status})

    run_policy_episodes(
        [start(i) for i in range(len(episodes))],
        client,
        batch.slots,
        on_decision=on_decision,
        on_done=on_done,
        more=more if shared is not None else None,
    )
    return {job.job_id: results[job.job_id] for job, _ in episodes}


def _run_collect(job: EpisodeJob, ctx: WorkerContext, emit: EventSink) -> JobResult:
    """One demonstration: a batch of one (run_job fills in attempts, worker and wall time)."""
    return _run_collect_batch(EpisodeBatchJob(job.job_id, (job,)), ctx, emit, attempt=1)[job.job_id]


def _run_collect_batch(
    batch: EpisodeBatchJob, ctx: WorkerContext, emit: EventSink, attempt: int
) -> dict[str, JobResult]:
    """Simulate every demonstration of ``batch``, then publish the successful ones at once."""
    from uqvla_sim.dataset import DemonstrationWriter

    results: dict[str, JobResult] = {}
    done: list[tuple[EpisodeJob, object, EpisodeRecord, float]] = []
    for job in batch.episodes:
        start = time.perf_counter()
        try:
            demo, record, failed = _simulate_demo(job, ctx, emit)
        except Exception as exc:  # noqa: BLE001 - one demo's failure is that demo's result
            demo, record, failed = (
                None,
                None,
                _failed(job, getattr(exc, "code", "") or "INTERNAL", exc),
            )
        if failed is not None:
            failed.wall_s = time.perf_counter() - start
            results[job.job_id] = failed
        else:
            done.append((job, demo, record, time.perf_counter() - start))
    if done:
        first = batch.episodes[0]
        writer = DemonstrationWriter(
            first.dataset_root, allow_mixed_suites=first.allow_mixed_suites
        )
        indices = writer.append_many([demo for _, demo, _, _ in done])
        for (job, _, record, wall), index in zip(done, indices, strict=True):
            try:
                _mark_recorded(job, ctx, index)
                result = JobResult(job.job_id, "ok", record=record, episode_index=index)
            except ServiceUnavailable as exc:
                result = _failed(job, "UNAVAILABLE", exc)
            result.wall_s = wall
            results[job.job_id] = result
    for job in batch.episodes:
        r = results[job.job_id]
        r.task_id, r.attempts, r.worker = job.task_id, attempt, worker_name()
    return {job.job_id: results[job.job_id] for job in batch.episodes}


def _simulate_demo(
    job: EpisodeJob, ctx: WorkerContext, emit: EventSink
) -> tuple[object, EpisodeRecord, JobResult | None]:
    """The expert's demonstration (retried with fresh seeds), or the failure to report."""
    env = ctx.env(job)
    build_s = ctx.last_build_s
    demo = record = None
    for k in range(job.expert_attempts):
        demo, record = collect_demonstration(
            env,
            init_state_id=job.init_state_id,
            expert_seed=job.expert_seed + 1_000_003 * k,
            max_steps=job.runner.max_steps,
            instruction=job.runner.instruction,
            query_id=job.query_id,
            query_index=job.query_index,
            demo_id=job.job_id,  # idempotency key: a retried job never adds a second episode
            on_step=lambda s: emit("step", job.job_id, {"step": s}) if s % 20 == 0 else None,
            render=job.runner.render,
        )
        if demo.success:
            break
    record.env_build_s = build_s
    if not demo.success and not job.keep_failed:
        return (
            demo,
            record,
            JobResult(
                job.job_id,
                "failed",
                record=record,
                error={
                    "type": "ExpertFailed",
                    "code": "EXPERT_FAILED",
                    "message": f"the scripted expert did not succeed on {job.task_id} "
                    f"init state {job.init_state_id} in {job.expert_attempts} attempts",
                },
            ),
        )
    return demo, record, None


def _mark_recorded(job: EpisodeJob, ctx: WorkerContext, index: int) -> None:
    """Tell the service that the query's demonstration is published (query jobs only)."""
    if job.query_id and job.service:
        client = ctx.client(job)
        call_service(
            lambda: client.mark_recorded(job.query_id, episode_ref=f"{job.dataset_root}#{index}"),
            f"mark_recorded {job.query_id}",
            job.runner.retry,
            where=job.service,
        )


def _failed(job: EpisodeJob | CallJob, code: str, exc: BaseException) -> JobResult:
    return JobResult(
        job.job_id,
        "failed",
        error={
            "type": type(exc).__name__,
            "code": str(code),
            "message": str(exc),
            "traceback": "".join(traceback.format_exception(exc))[-4000:],
        },
    )
