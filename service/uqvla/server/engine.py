"""Dynamic batching across concurrent requests, shaped like a scheduler step.

    step(): drain the queue (up to ``max_batch`` observations; waiting at most
            ``max_wait_ms`` for as many as the previous pass ran)
            -> one ``score_batch`` pass in the worker thread (off the event loop)
            -> resolve each request's future with its rows and timings.

Requests with different sampling options (B, N_s, noise mode, estimators) never share a
pass, nor do requests of different ``group``s (pool scoring passes its own: a pass's numbers
depend on its composition at ~1e-8, so a pool is scored in the same chunks whatever act calls
arrive meanwhile); the oldest request's options and group pick the pass, the others wait for a
later step. The queue is bounded (``QueueFull`` -> RESOURCE_EXHAUSTED / 503), deadlines are
checked before compute, and per-observation seeds make results independent of how requests
were batched up to that ~1e-8 rounding.
A pass asks ``_nobody_waits`` between Euler steps and is abandoned once every request in it
has passed its deadline or lost its caller (issue 11: the engine never finishes a batch
nobody waits for, so one huge call with a short deadline cannot stall the next callers).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections import deque
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from uqvla.scoring import BatchAbandoned
from uqvla.server.errors import DeadlineExceeded, QueueFull, ShuttingDown
from uqvla.server.models import ModelManager
from uqvla.server.scoring import score_batch

log = logging.getLogger("uqvla.server.engine")

ScoreFn = Callable[..., Any]  # signature of uqvla.scoring.score_batch


@dataclass(frozen=True)
class ScoreOptions:
    """Everything besides the observation that changes the numbers; the batching key."""

    num_samples: int = 5
    num_steps: int = 10
    noise_mode: str = "two_way"
    estimators: tuple[str, ...] = ("vfd",)  # always contains "vfd", sorted after it


@dataclass
class EngineResult:
    actions: np.ndarray  # (n, H, D) float32, env units
    scores: list[dict[str, float]]  # one row per observation
    version: str
    queue_ms: float
    compute_ms: float
    total_ms: float
    batch_size: int
    samples: np.ndarray | None = None  # (n, B, H, D) float32 when "stac" was asked for


@dataclass(eq=False)  # identity: items hold arrays
class _Item:
    observations: Sequence[Any]
    seeds: Sequence[int]
    options: ScoreOptions
    future: asyncio.Future
    enqueued: float
    deadline: float
    group: str = ""
    size: int = field(init=False)

    def __post_init__(self) -> None:
        self.size = len(self.observations)


class BatchObserver:
    """Hook for metrics; the default does nothing."""

    def on_batch(self, size: int, compute_s: float, queue_depth: int) -> None: ...

    def on_queue_depth(self, depth: int) -> None: ...


class Engine:
    def __init__(
        self,
        models: ModelManager,
        *,
        max_batch: int = 16,
        max_wait_ms: float = 5.0,
        max_queue: int = 256,
        retry_after_s: float = 1.0,
        score_fn: ScoreFn = score_batch,
        observer: BatchObserver | None = None,
        torch_threads: int | None = None,
    ) -> None:
        import torch

        self.models = models
        # torch's intra-op threads are a per-thread setting (OpenMP's): the worker thread below
        # keeps the count of whichever thread made it, and a pass's numbers depend on it (the
        # pool scores of one study differed at 1e-8 with the controller's history). Every pass
        # sets this count first: ``torch_threads``, or the constructing thread's count.
        self.torch_threads = torch_threads or torch.get_num_threads()
        self.max_batch = max_batch
        self.max_wait_s = max_wait_ms / 1000.0
        self.max_queue = max_queue
        self.retry_after_s = retry_after_s
        self._score_fn = score_fn
        self._observer = observer or BatchObserver()
        self._pending: deque[_Item] = deque()
        self._queued_obs = 0
        self._wakeup: asyncio.Event | None = None
        self._task: asyncio.Task | None = None
        self._closing = False
        # fill target of the next pass: the observations of the last pass plus those that
        # queued while it ran, i.e. how many callers are active right now
        self._expected = 1
        self._free_since = 0.0  # when the last pass finished (monotonic): the engine is idle since
        # one worker: the ensemble lives on one device and one pass uses all of it
        self._worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix="uqvla-engine")

    # ---- lifecycle -------------------------------------------------------------------

    async def start(self) -> None:
        self._wakeup = asyncio.Event()
        self._closing = False
        self._task = asyncio.create_task(self._run(), name="uqvla-engine")

    async def stop(self) -> None:
        """Refuse new work, finish what is queued, then stop the worker."""
        self._closing = True
        if self._wakeup is not None:
            self._wakeup.set()
        if self._task is not None:
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
        self._worker.shutdown(wait=True)

    @property
    def closing(self) -> bool:
        return self._closing

    @property
    def queue_depth(self) -> int:
        return self._queued_obs

    # ---- submission ------------------------------------------------------------------

    async def submit(
        self,
        observations: Sequence[Any],
        seeds: Sequence[int],
        options: ScoreOptions,
        timeout_s: float,
        group: str = "",
    ) -> EngineResult:
        if self._closing or self._wakeup is None:
            raise ShuttingDown("the server is shutting down")
        n = len(observations)
        if self._queued_obs + n > self.max_queue:
            raise QueueFull(
                f"queue full ({self._queued_obs} observations waiting, max {self.max_queue})",
                retry_after=self.retry_after_s,
            )
        self.models.require()  # FAILED_PRECONDITION before queueing when nothing is loaded
        now = time.monotonic()
        item = _Item(
            observations=observations,
            seeds=seeds,
            options=options,
            future=asyncio.get_running_loop().create_future(),
            enqueued=now,
            deadline=now + timeout_s,
            group=group,
        )
        self._pending.append(item)
        self._queued_obs += n
        self._observer.on_queue_depth(self._queued_obs)
        self._wakeup.set()
        try:
            return await asyncio.wait_for(asyncio.shield(item.future), timeout_s)
        except TimeoutError:
            raise DeadlineExceeded(f"no result within the {timeout_s:.3f} s deadline") from None
        finally:
            # deadline passed or the caller went away (gRPC cancel, HTTP disconnect): free the
            # queue slot now; a batch already computing just drops this result
            if not item.future.done():
                item.future.cancel()
                if item in self._pending:
                    self._pending.remove(item)
                    self._queued_obs -= item.size
                    self._observer.on_queue_depth(self._queued_obs)

    # ---- the scheduler step ----------------------------------------------------------

    async def _run(self) -> None:
        assert self._wakeup is not None
        while True:
            if not self._pending:
                if self._closing:
                    return
                self._wakeup.clear()
                await self._wakeup.wait()
                continue
            await self._wait_to_fill()
            batch = self._take_batch()
            if batch:
                await self._execute(batch)

    async def _wait_to_fill(self) -> None:
        """Wait until the queue holds as many observations as were active during the previous
        pass (its own plus those that queued meanwhile), at most
        max_wait_ms after the engine could first have started (the later of the oldest
        arrival and the end of the previous pass).

        Closed-loop clients come back together, and a lone client never waits for company
        that is not coming. Counting from the end of the previous pass (not only from the
        oldest arrival) matters: requests that arrived while a pass was computing would
        otherwise go alone the moment it ends, and the clients just answered, who come back
        a millisecond or two later, would form a second small pass; with 8 closed-loop
        clients the passes then settle into a split (2 + 6, 4 + 4) instead of 8.
        """
        assert self._wakeup is not None
        fill_until = max(self._pending[0].enqueued, self._free_since) + self.max_wait_s
        target = min(self.max_batch, self._expected)
        while self._queued_obs < target and not self._closing:
            remaining = fill_until - time.monotonic()
            if remaining <= 0:
                return
            self._wakeup.clear()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._wakeup.wait(), remaining)

    def _take_batch(self) -> list[_Item]:
        now = time.monotonic()
        key = None
        batch: list[_Item] = []
        size = 0
        keep: deque[_Item] = deque()
        while self._pending:
            item = self._pending.popleft()
            if item.future.done():  # the caller gave up (deadline / cancelled)
                self._queued_obs -= item.size
                continue
            if item.deadline <= now:
                self._queued_obs -= item.size
                item.future.set_exception(DeadlineExceeded("deadline passed while queued"))
                continue
            if key is None:
                key = (item.options, item.group)
            fits = size == 0 or size + item.size <= self.max_batch
            if (item.options, item.group) == key and fits:
                batch.append(item)
                size += item.size
                self._queued_obs -= item.size
            else:
                keep.append(item)
        self._pending = keep
        self._observer.on_queue_depth(self._queued_obs)
        return batch

    async def _execute(self, batch: list[_Item]) -> None:
        loaded = self.models.current  # captured once: a reload swaps only later batches
        started = time.monotonic()
        observations = [o for it in batch for o in it.observations]
        seeds = [s for it in batch for s in it.seeds]
        opts = batch[0].options
        try:
            if loaded is None:
                self.models.require()  # raises FAILED_PRECONDITION
            actions, rows, samples = await asyncio.get_running_loop().run_in_executor(
                self._worker,
                self._compute,
                loaded.members,
                observations,
                seeds,
                opts,
                _nobody_waits(batch),
                loaded.fused_cache,
                getattr(loaded, "rnd", None),
            )
        except BatchAbandoned:
            log.info("abandoned a batch of %d observations: nobody waits for it", len(observations))
            self._free_since = time.monotonic()
            for it in batch:  # normally all done already; a deadline may have passed just now
                if not it.future.done():
                    it.future.set_exception(DeadlineExceeded("deadline passed during compute"))
            return
        except Exception as exc:  # noqa: BLE001 - each request gets the batch's error
            # a bad observation in one request must not fail the others: retry one by one
            if len(batch) > 1:
                for it in batch:
                    await self._execute([it])
                return
            log.info("batch failed: %s", exc)
            for it in batch:
                if not it.future.done():
                    it.future.set_exception(exc)
            return
        done = time.monotonic()
        # callers that queued during this pass belong to the same crowd: without them the
        # target would lock onto a split (4 + 4 with 8 closed-loop clients: each half finds
        # the other half already waiting and never waits for it)
        self._expected = len(observations) + self._queued_obs
        self._free_since = done
        compute_ms = (done - started) * 1000.0
        self._observer.on_batch(len(observations), done - started, self._queued_obs)
        offset = 0
        for it in batch:
            sl = slice(offset, offset + it.size)
            offset += it.size
            if it.future.done():
                continue
            it.future.set_result(
                EngineResult(
                    actions=actions[sl],
                    scores=rows[sl],
                    version=loaded.version,
                    queue_ms=(started - it.enqueued) * 1000.0,
                    compute_ms=compute_ms,
                    total_ms=(done - it.enqueued) * 1000.0,
                    batch_size=len(observations),
                    samples=None if samples is None else samples[sl],
                )
            )

    def _compute(
        self,
        members: list[Any],
        observations: list[Any],
        seeds: list[int],
        opts: ScoreOptions,
        should_stop: Callable[[], bool] | None = None,
        fused_cache: Any = None,
        rnd: Any = None,
    ) -> tuple[np.ndarray, list[dict[str, float]], np.ndarray | None]:
        import torch

        # only a version that has an RND-OE predictor passes one (injected score functions
        # need not know the argument)
        extra = {"rnd": rnd} if rnd is not None else {}
        if torch.get_num_threads() != self.torch_threads:
            torch.set_num_threads(self.torch_threads)
        with torch.inference_mode():
            result = self._score_fn(
                members,
                observations,
                seeds,
                num_samples=opts.num_samples,
                num_steps=opts.num_steps,
                noise_mode=opts.noise_mode,
                estimators=opts.estimators,
                should_stop=should_stop,
                fused_cache=fused_cache,
                **extra,
            )
        actions = result.actions.detach().to("cpu", dtype=torch.float32).numpy()
        cols = {
            k: v.detach().to("cpu", dtype=torch.float64).numpy() for k, v in result.scores.items()
        }
        rows = [{k: float(col[i]) for k, col in cols.items()} for i in range(len(observations))]
        samples = getattr(result, "samples", None)  # injected score functions may have none
        if samples is not None:
            samples = samples.detach().to("cpu", dtype=torch.float32).numpy()
        return actions, rows, samples


def _nobody_waits(batch: list[_Item]) -> Callable[[], bool]:
    """True once every request of ``batch`` is past its deadline or was given up (its future is
    done: the caller's deadline fired or it went away). Called from the worker thread between
    Euler steps: it only reads a flag and a float per request, nothing that needs the loop."""

    def check() -> bool:
        now = time.monotonic()
        return all(it.future.done() or it.deadline <= now for it in batch)

    return check
