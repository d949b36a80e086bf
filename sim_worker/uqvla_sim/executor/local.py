"""Local worker processes (multiprocessing): the embedded default executor.

Workers are spawned (a fresh interpreter each) unless ``start_method="forkserver"``: then they
fork from the fork server with its preloaded modules (``fork_server``; the controller's
member-training processes) and get the parent's environment as of their start, like a spawned
worker.

Each worker is a long-lived process (environments and connections are cached between jobs)
talking to the parent over its own pipe. The parent waits on every pipe and every process
sentinel at once, so a worker that dies (OOM-killed, segfault in the renderer, SIGKILL) is seen
immediately; its job goes back to the front of the queue and runs on another, freshly started
worker process. Results are stored by job id, first one wins, so nothing is counted twice.

Episodes go to the worker most likely to have their environment cached (``_pick``): building a
tabletop scene costs ~1.1 CPU s with a GL context (~0.2 s without), and a study with more
tasks than a worker cached (10 against 6, before envs without a GL context got a budget of
their own) rebuilt one for every second rollout when jobs went to whichever worker was free.
Which worker runs an episode never changes its numbers (its seeds are its own).

Rollouts submitted with ``submit_lockstep`` share one queue: a worker steps up to K of them in
lockstep (one batched act call per step) and, whenever a slot frees, asks the parent for the
next one. A worker whose episodes ended early (successes end before the horizon) so takes
work the other would have run after its own, where a fixed split per worker left it idle
while the other finished. Each episode's result comes back the moment it ends.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import time
from collections import Counter, OrderedDict, deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from multiprocessing.connection import Connection, wait

from uqvla_sim.executor import fork_server
from uqvla_sim.executor.base import EventCallback, Executor, dead_worker_result
from uqvla_sim.heap import freeze_new_imports
from uqvla_sim.jobs import (
    MAX_CACHED_ENVS,
    MAX_CACHED_LOWDIM_ENVS,
    EpisodeBatchJob,
    EpisodeJob,
    JobResult,
    WorkerContext,
    cache_limit,
    env_renders,
    run_job,
)

JobFn = Callable[..., JobResult]
STARTUP_TIMEOUT_S = 300.0  # spawn + imports + first env build, on a loaded 2-core host


class _ParentQueue:
    """The worker's side of the shared rollout queue: requests over its pipe to the parent,
    which answers only these while the worker runs a job."""

    def __init__(self, conn: Connection) -> None:
        self._conn = conn

    def take(self, n: int) -> list[tuple[EpisodeJob, int]]:
        self._conn.send(("take", n))
        kind, taken = self._conn.recv()
        if kind != "taken":
            raise RuntimeError(f"executor: expected the queue's answer, got {kind!r}")
        return taken

    def done(self, result: JobResult) -> None:
        self._conn.send(("episode", result))


def _worker_main(conn: Connection, job_fn: JobFn, env: dict[str, str] | None = None) -> None:
    fork_server.apply_env(env)  # forked: the parent's environment, not the fork server's
    ctx = WorkerContext()
    ctx.queue = _ParentQueue(conn)

    def emit(kind: str, job_id: str, data: dict) -> None:
        conn.send(("event", kind, job_id, data))

    try:
        while True:
            msg = conn.recv()
            if msg is None:
                break
            job, attempt = msg
            result = job_fn(job, ctx, emit, attempt)
            conn.send(("result", result))
            freeze_new_imports()  # after the result: the parent is not kept waiting
    except (EOFError, KeyboardInterrupt, BrokenPipeError):
        pass
    finally:
        ctx.close()


@dataclass
class _Worker:
    name: str
    process: mp.process.BaseProcess
    conn: Connection
    job: EpisodeJob | None = None
    attempt: int = 0
    assigned_at: float = 0.0
    started_at: float | None = None  # when the worker reported the job started
    state: _JobState | None = None
    # a lockstep batch's episodes without a result yet, by job id (its own and those it took)
    group: dict[str, _JobState] = field(default_factory=dict)
    fits: Callable[[_JobState], bool] | None = None  # which rollouts that batch may take
    dead: bool = False
    # env keys of the episodes (and pool renders) it ran last, most recent last, each with the
    # most instances of that env its lockstep slots stepped at once: the executor's guess at
    # what its env cache holds (a wrong guess costs one env build, never a different result)
    recent: OrderedDict[tuple, int] = field(default_factory=OrderedDict)


@dataclass
class _JobState:
    job: EpisodeJob
    deaths: list[str] = field(default_factory=list)
    slots: int = 0  # > 0: a rollout of the shared queue, run up to this many in lockstep


class LocalProcessExecutor(Executor):
    def __init__(
        self,
        num_workers: int = 2,
        *,
        max_retries: int = 1,
        job_timeout_s: float | None = None,
        job_fn: JobFn = run_job,
        start_method: str = "spawn",
        env_affinity: bool = True,
    ) -> None:
        super().__init__()
        if num_workers < 1:
            raise ValueError("num_workers: must be >= 1")
        if max_retries < 0:
            raise ValueError("max_retries: must be >= 0")
        self.num_workers = num_workers
        self.max_retries = max_retries
        # A job running longer than this since it started in its worker (a wedged renderer, a
        # hung connection) has its worker killed: a worker death, so retried, then failed.
        self.job_timeout_s = job_timeout_s
        self._job_fn = job_fn
        # False: first come, first served (bench/env_affinity.py compares the two)
        self.env_affinity = env_affinity
        if start_method == fork_server.METHOD and not fork_server.available():
            start_method = "spawn"  # a platform without one (Windows)
        self._mp = mp.get_context(start_method)
        self._pass_env = start_method == fork_server.METHOD
        self._workers: list[_Worker] = []
        self._queue: deque[_JobState] = deque()
        self._results: dict[str, JobResult] = {}
        self._started = 0
        self._batches = 0  # lockstep batches made, for their ids

    # ---- public ---------------------------------------------------------------------------

    def submit_lockstep(self, jobs: Iterable[EpisodeJob], slots: int) -> list[str]:
        """Rollouts for the shared queue: each worker steps up to ``slots`` of them in
        lockstep and refills its free slots from the queue; one result per episode."""
        if slots < 1:
            raise ValueError(f"slots: must be >= 1, got {slots}")
        ids = []
        for job in jobs:
            if not isinstance(job, EpisodeJob) or job.mode not in ("evaluate", "calibrate"):
                raise ValueError(
                    f"jobs: {getattr(job, 'job_id', job)!r} is not a rollout (evaluate, calibrate)"
                )
            if job.job_id in self._submitted:
                raise ValueError(f"job_id: {job.job_id!r} was already submitted")
            self._submitted[job.job_id] = job
            self._queue.append(_JobState(job, slots=slots))
            ids.append(job.job_id)
        return ids

    def worker_pids(self) -> dict[str, int]:
        return {w.name: w.process.pid for w in self._workers if not w.dead}

    def gather(self, on_event: EventCallback | None = None) -> dict[str, JobResult]:
        emit = on_event or (lambda kind, job_id, data: None)
        while self._queue or any(w.job is not None for w in self._workers):
            self._fill_workers()
            self._assign(emit)
            busy = [w for w in self._workers if w.job is not None]
            waitables = [w.conn for w in busy] + [w.process.sentinel for w in busy]
            for ready in wait(waitables, timeout=1.0):
                worker = next(w for w in busy if ready in (w.conn, w.process.sentinel))
                self._service(worker, emit)
            for worker in busy:  # a death can be noticed without its sentinel in `ready`
                if not worker.dead and not worker.process.is_alive():
                    self._service(worker, emit)
            self._kill_overdue()
        return {job_id: self._results[job_id] for job_id in self._submitted}

    def close(self) -> None:
        for w in self._workers:
            if not w.dead:
                with contextlib.suppress(BrokenPipeError, OSError):
                    w.conn.send(None)
        for w in self._workers:
            w.process.join(timeout=10)
            if w.process.is_alive():
                w.process.kill()
                w.process.join()
            w.conn.close()
        self._workers.clear()

    # ---- internals ------------------------------------------------------------------------

    def _enqueue(self, job: EpisodeJob) -> None:
        self._queue.append(_JobState(job))

    def _fill_workers(self) -> None:
        for w in self._workers:  # an idle worker may have died between jobs
            if w.job is None and not w.process.is_alive():
                w.dead = True
        alive = [w for w in self._workers if not w.dead]
        self._workers = alive
        needed = min(self.num_workers, len(alive) + len(self._queue)) - len(alive)
        for _ in range(max(0, needed)):
            parent, child = self._mp.Pipe(duplex=True)
            self._started += 1
            env = dict(os.environ) if self._pass_env else None
            process = self._mp.Process(
                target=_worker_main,
                args=(child, self._job_fn, env),
                name=f"uqvla-sim-worker-{self._started}",
                daemon=True,
            )
            process.start()
            child.close()
            self._workers.append(_Worker(f"worker-{self._started}", process, parent))

    def _kill_overdue(self) -> None:
        if self.job_timeout_s is None:
            return
        now = time.monotonic()
        for w in self._workers:
            if w.job is None or w.dead:
                continue
            if w.started_at is None:  # a fresh worker still importing: generous start-up limit
                overdue = now - w.assigned_at > max(self.job_timeout_s, STARTUP_TIMEOUT_S)
            else:
                overdue = now - w.started_at > self.job_timeout_s
            if overdue:
                w.process.kill()  # noticed as a death by the next wait()

    def _pick(self, worker: _Worker, fits: Callable[[_JobState], bool] | None = None) -> _JobState:
        """Take the next job for ``worker`` off the queue: a retried job first; else the first
        episode whose env it has cached and no slot of its lockstep batch is stepping; else the
        first whose env none of its slots steps and no other worker ran last (so workers split
        the tasks between them, and a batch's slots different tasks); else the head of the
        queue. ``fits``: only jobs it accepts (the caller checked one exists)."""
        queue = [(i, s) for i, s in enumerate(self._queue) if fits is None or fits(s)]
        if queue[0][1].deaths or not self.env_affinity:
            return self._take(worker, queue[0][0])
        others = {k for w in self._workers if w is not worker and not w.dead for k in w.recent}
        busy = self._busy(worker)
        choice = fresh = None
        for i, state in queue:
            key = _env_key(state.job)
            if key is not None and worker.recent.get(key, 0) > busy[key]:
                choice = i
                break
            if fresh is None and key is not None and not busy[key] and key not in others:
                fresh = i
        i = choice if choice is not None else (fresh if fresh is not None else queue[0][0])
        return self._take(worker, i)

    @staticmethod
    def _busy(worker: _Worker) -> Counter:
        """Env keys the episodes of the worker's lockstep batch step, or will (one instance each)."""
        return Counter(k for s in worker.group.values() if (k := _env_key(s.job)) is not None)

    def _take(self, worker: _Worker, i: int) -> _JobState:
        state = self._queue[i]
        del self._queue[i]
        key = _env_key(state.job)
        if key is not None:
            worker.recent[key] = max(worker.recent.get(key, 0), self._busy(worker)[key] + 1)
            worker.recent.move_to_end(key)
            self._forget_evicted(worker, key)
        return state

    @staticmethod
    def _forget_evicted(worker: _Worker, key: tuple) -> None:
        """Drop from ``worker.recent`` what its env cache has evicted by now: the least recent
        envs of ``key``'s kind beyond that kind's budget (``WorkerContext.env``)."""
        limit = cache_limit(key, MAX_CACHED_ENVS, MAX_CACHED_LOWDIM_ENVS)
        limit = max(limit, len(worker.group) + 1)
        same_kind = [k for k in worker.recent if env_renders(k) == env_renders(key)]
        while sum(worker.recent[k] for k in same_kind) > limit:
            del worker.recent[same_kind.pop(0)]

    def _assign(self, emit: EventCallback) -> None:
        for worker in self._workers:
            if worker.job is None and not worker.dead and self._queue:
                state = self._pick(worker)
                if state.slots:
                    worker.job = self._lockstep_batch(worker, state)
                    worker.attempt = max(len(s.deaths) + 1 for s in worker.group.values())
                else:
                    worker.job, worker.state = state.job, state
                    worker.attempt = len(state.deaths) + 1
                worker.assigned_at, worker.started_at = time.monotonic(), None
                try:
                    worker.conn.send((worker.job, worker.attempt))
                except (BrokenPipeError, OSError):
                    self._on_death(worker, emit)

    def _lockstep_batch(self, worker: _Worker, first: _JobState) -> EpisodeBatchJob:
        """``first`` and its share of the queue's rollouts as one lockstep batch for ``worker``:
        at most ``slots``, and no more than an even split over the idle workers, so every
        worker starts with work and the rest is taken slot by slot as episodes end."""
        idle = sum(1 for w in self._workers if w.job is None and not w.dead)
        fits = self._fits(first)
        waiting = 1 + sum(1 for s in self._queue if fits(s))
        worker.group, worker.fits = {first.job.job_id: first}, fits
        while len(worker.group) < min(first.slots, -(-waiting // max(1, idle))):
            state = self._pick(worker, fits)  # sees the batch's episodes so far
            worker.group[state.job.job_id] = state
        states = list(worker.group.values())
        self._batches += 1
        return EpisodeBatchJob(
            f"lockstep-{self._batches}",
            tuple(s.job for s in states),
            slots=first.slots,
            refill=True,
        )

    @staticmethod
    def _fits(first: _JobState) -> Callable[[_JobState], bool]:
        """Rollouts that may share ``first``'s lockstep batch (one client: the same service)."""
        key = (first.slots, first.job.service, first.job.token)
        return lambda s: s.slots > 0 and (s.slots, s.job.service, s.job.token) == key

    def _give_more(self, worker: _Worker, n: int) -> None:
        """Answer a lockstep worker's request for up to ``n`` more rollouts."""
        taken: list[tuple[EpisodeJob, int]] = []
        fits = worker.fits
        while fits is not None and len(taken) < n and any(fits(s) for s in self._queue):
            state = self._pick(worker, fits)
            worker.group[state.job.job_id] = state
            taken.append((state.job, len(state.deaths) + 1))
        if taken:
            worker.started_at = time.monotonic()  # the time limit counts per episode taken
        worker.conn.send(("taken", taken))

    def _service(self, worker: _Worker, emit: EventCallback) -> None:
        # Drain everything the worker said before deciding whether it died.
        try:
            while worker.conn.poll():
                msg = worker.conn.recv()
                if msg[0] == "event":
                    _, kind, job_id, data = msg
                    if kind == "started":  # the time limit counts from here, not from spawn
                        worker.started_at = time.monotonic()
                    lockstep = worker.fits is not None  # set for lockstep batches only
                    if kind == "finished" and lockstep and job_id == worker.job.job_id:
                        continue  # a lockstep batch: each of its episodes said "finished"
                    emit(kind, job_id, {**data, "worker_name": worker.name})
                elif msg[0] == "take":
                    self._give_more(worker, msg[1])
                elif msg[0] == "episode":  # one rollout of a lockstep batch ended
                    self._store_episode(worker, msg[1], emit)
                elif msg[0] == "result" and worker.fits is not None:
                    self._end_lockstep(worker, msg[1], emit)
                elif msg[0] == "result":
                    self._store(msg[1], emit)
                    worker.job = worker.state = None
        except (EOFError, OSError):
            pass
        if not worker.process.is_alive():
            self._on_death(worker, emit)

    def _store(self, result: JobResult, emit: EventCallback) -> None:
        if result.job_id in self._results:  # a late duplicate: the first result stands
            return
        self._results[result.job_id] = result
        if not result.ok:
            emit("failed", result.job_id, {"error": result.error or {}})

    def _store_episode(self, worker: _Worker, result: JobResult, emit: EventCallback) -> None:
        state = worker.group.pop(result.job_id, None)
        if state is not None:
            result.attempts = len(state.deaths) + 1
            self._store(result, emit)
            worker.started_at = time.monotonic()

    def _end_lockstep(self, worker: _Worker, result: JobResult, emit: EventCallback) -> None:
        """The batch's own result: every episode the worker did not report one by one (none,
        unless the batch failed as a whole) gets its result from it."""
        value = result.value if result.ok and isinstance(result.value, dict) else {}
        for job_id, state in list(worker.group.items()):
            episode = value.get(job_id) or JobResult(
                job_id,
                "failed",
                task_id=state.job.task_id,
                attempts=len(state.deaths) + 1,
                error=result.error or {"type": "Missing", "message": "no result from the batch"},
            )
            self._store_episode(worker, episode, emit)
        worker.group, worker.fits = {}, None
        worker.job = worker.state = None

    def _on_death(self, worker: _Worker, emit: EventCallback) -> None:
        if worker.dead:
            return
        worker.dead = True
        worker.process.join(timeout=1)
        job, state = worker.job, worker.state
        states = [state] if state is not None else list(worker.group.values())
        worker.job = worker.state = None
        worker.group, worker.fits = {}, None
        if job is None:
            return
        for state in states:  # a lockstep batch: every episode that had no result yet
            if state.job.job_id not in self._results:
                self._retry_or_fail(worker, state, emit)

    def _retry_or_fail(self, worker: _Worker, state: _JobState, emit: EventCallback) -> None:
        job = state.job
        state.deaths.append(
            f"{worker.name} (pid {worker.process.pid}) exited with code {worker.process.exitcode}"
        )
        if len(state.deaths) <= self.max_retries:
            emit(
                "retry", job.job_id, {"reason": state.deaths[-1], "attempt": len(state.deaths) + 1}
            )
            self._queue.appendleft(state)  # a fresh worker process picks it up
        else:
            self._store(dead_worker_result(job, state.deaths), emit)


_ENV_FIELDS = ("task_id", "camera_size", "env_kwargs")


def _env_key(job: object) -> tuple | None:
    """The cache key of the env a job steps or renders: episodes, and any other job naming a
    task, camera size and env kwargs (the controller's pool renders, which fetch their env
    through ``WorkerContext.env`` too); None for the rest (batches, calls). Without a key,
    the pool's 24 renders in ``bench/study.py`` went to whichever worker was free, so both
    workers built a rendering env of every task."""
    if isinstance(job, EpisodeJob) or all(hasattr(job, f) for f in _ENV_FIELDS):
        return WorkerContext.env_key(job)
    return None
