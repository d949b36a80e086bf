"""Fan-out of episodes (demonstrations, rollouts, pool renders) to the sim workers' executor.

One executor lives for the whole experiment, so worker processes keep their environments
(compiling a robosuite model takes seconds) between stages and rounds. Member-training jobs
run on the same Ray cluster (each task with its own resource request) or, locally, on their
own pool of processes (one per member), so training never waits for an env worker and keeps
torch out of the env workers' memory.
"""

from __future__ import annotations

import hashlib
import threading
from collections.abc import Sequence

from tqdm.auto import tqdm

from uqvla.controller.config import ExecutorConfig
from uqvla.controller.pool import RenderJob, controller_job
from uqvla_sim.executor import fork_server
from uqvla_sim.jobs import CallJob, EpisodeBatchJob, EpisodeJob, JobResult
from uqvla_sim.runner import safe_id


def stable_seed(*parts: object) -> int:
    """A seed from names (stable across processes, unlike hash())."""
    digest = hashlib.sha256("/".join(map(str, parts)).encode()).digest()
    return int.from_bytes(digest[:4], "little")


# What a local member-training process imports before its first step, ~6 s of CPU each on the
# study machine: the fork server imports it once and the training processes fork from it.
TRAINING_PRELOAD = (
    "torch._dynamo",  # the optimizer's first zero_grad imports it (~1.3 s)
    "pandas",
    "uqvla.controller.member_training",
    "uqvla.controller.training",
    "uqvla.controller.datasets",
    "uqvla.ensemble",
    "uqvla.training",
)

SMOLVLA_PRELOAD = (  # imported inside the functions that train a SmolVLA member
    "lerobot.datasets.lerobot_dataset",
    "lerobot.policies.smolvla.modeling_smolvla",
    "lerobot.processor",
    "uqvla.policies.lerobot.member",
    "uqvla.training.smolvla",
)


def training_preload(policy_kind: str) -> tuple[str, ...]:
    """The fork server's imports for members of ``policy_kind`` (SmolVLA adds LeRobot's policy
    and transformers, seconds more, which only its members need)."""
    return TRAINING_PRELOAD + (SMOLVLA_PRELOAD if policy_kind == "smolvla" else ())


class Workers:
    def __init__(
        self,
        config: ExecutorConfig,
        training_workers: int = 2,
        *,
        parallel_training: bool = False,
        training_preload: Sequence[str] = TRAINING_PRELOAD,
    ) -> None:
        """parallel_training: members will train as executor jobs; locally, the fork server
        their processes fork from starts now, importing ``training_preload`` while the first
        stages run."""
        self.config = config
        self.training_workers = config.training_workers or training_workers
        self._training_start = "spawn"
        if parallel_training and config.kind == "local" and fork_server.start(training_preload):
            self._training_start = fork_server.METHOD
        self._executor = None
        self._render_executor = None
        self._training_executor = None
        # Concurrent arm chains share these executors; one stage's jobs at a time per executor
        # (each call submits and gathers its own jobs), the executors' FIFO does the rest.
        self._lock = threading.Lock()
        self._busy: dict[int, threading.Lock] = {}
        if config.kind == "ray":
            self._ensure()  # an unreachable cluster fails here, before any work is done

    def _ensure(self):
        with self._lock:
            return self._ensure_unlocked()

    def _ensure_unlocked(self):
        if self._executor is None:
            from uqvla_sim.executor import make_executor

            if self.config.kind == "local":
                self._executor = make_executor("local", self.config.workers, job_fn=controller_job)
            else:
                self._executor = make_executor(
                    "ray", self.config.workers, address=self.config.ray_address
                )
        return self._executor

    def _local(self):
        """Pool renders need the controller's job function, which only local workers run."""
        if self.config.kind == "local":
            return self._ensure()
        with self._lock:
            if self._render_executor is not None:
                return self._render_executor
            from uqvla_sim.executor import make_executor

            self._render_executor = make_executor("local", 1, job_fn=controller_job)
            return self._render_executor

    def _training(self):
        """Its own executor, so members train while another stage's episodes run: local
        processes, or a second handle on the same Ray cluster (tasks with their resources)."""
        if self.config.kind != "local":
            self._ensure()  # connects Ray; the training handle below reuses the connection
        with self._lock:
            if self._training_executor is None:
                from uqvla_sim.executor import make_executor

                if self.config.kind == "local":
                    self._training_executor = make_executor(
                        "local", self.training_workers, start_method=self._training_start
                    )
                else:
                    self._training_executor = make_executor(
                        "ray", self.training_workers, address=self.config.ray_address
                    )
            return self._training_executor

    def run_training(self, jobs: Sequence[CallJob], desc: str) -> dict[str, JobResult]:
        """Member-training jobs, one result each (a killed process's job is retried once)."""
        return self._run(self._training(), jobs, desc, unit="member")

    def run(self, jobs: Sequence[EpisodeJob | RenderJob], desc: str) -> dict[str, JobResult]:
        """Run ``jobs`` to one result each, with a progress bar; results keyed by job id."""
        if not jobs:
            return {}
        renders = [isinstance(j, RenderJob) for j in jobs]
        if any(renders) and not all(renders):
            raise ValueError("jobs: pool renders and episodes go in separate calls")
        if renders[0]:
            return self._run(self._local(), jobs, desc)
        k = self.config.envs_per_worker
        if k > 1 and all(j.mode in ("evaluate", "calibrate") for j in jobs):
            executor = self._ensure()
            if hasattr(executor, "submit_lockstep"):  # local processes: one shared queue
                return self._run(executor, jobs, desc, lockstep=k)
            # Ray: a fixed share per worker (its tasks cannot ask the controller for more)
            n = min(self.config.workers, len(jobs))
            batches = [
                EpisodeBatchJob(safe_id(f"batch{i}-{jobs[i].job_id}"), tuple(jobs[i::n]), slots=k)
                for i in range(n)
            ]
            return self._run_batched(jobs, batches, desc)
        size = self.demo_batch_size(jobs)
        if size > 1:
            batches = [
                EpisodeBatchJob(safe_id(f"demos-{jobs[i].job_id}"), tuple(jobs[i : i + size]))
                for i in range(0, len(jobs), size)
            ]
            return self._run_batched(jobs, batches, desc)
        return self._run(self._ensure(), jobs, desc)

    def demo_batch_size(self, jobs: Sequence[EpisodeJob]) -> int:
        """Demonstrations per batch (one append each); 1 when the jobs are not all
        demonstrations of one dataset.

        The batch count is a multiple of the worker count, at least two per worker (so the
        last batches overlap other workers' appends), with batches of at most
        ``executor.demos_per_append``. A count that is not a multiple leaves one worker a whole
        batch to run after the other has finished: the main job's D_pre (39 demos, 2 workers)
        went 8+8+8 / 8+7, now 7+7+7 / 7+7+4.
        """
        if not all(j.mode == "collect" for j in jobs) or len({j.dataset_root for j in jobs}) > 1:
            return 1
        w, cap = self.config.workers, self.config.demos_per_append
        batches = w * max(2, -(-len(jobs) // (w * cap)))
        return max(1, min(cap, -(-len(jobs) // batches)))

    def _run_batched(
        self, jobs: Sequence[EpisodeJob], batches: Sequence[EpisodeBatchJob], desc: str
    ) -> dict[str, JobResult]:
        """``batches`` of ``jobs`` on the executor; one result per job, in job order."""
        out: dict[str, JobResult] = {}
        for batch_id, result in self._run(self._ensure(), batches, desc).items():
            batch = next(b for b in batches if b.job_id == batch_id)
            for job in batch.episodes:
                if result.ok:
                    out[job.job_id] = result.value[job.job_id]
                else:  # the batch's worker died on every attempt: each episode failed with it
                    out[job.job_id] = JobResult(
                        job.job_id,
                        "failed",
                        task_id=job.task_id,
                        attempts=result.attempts,
                        error=result.error,
                    )
        return {j.job_id: out[j.job_id] for j in jobs}

    def _run(
        self, executor, jobs, desc: str, unit: str = "ep", lockstep: int = 0
    ) -> dict[str, JobResult]:
        with self._lock:
            busy = self._busy.setdefault(id(executor), threading.Lock())
        with busy:
            return self._run_unlocked(executor, jobs, desc, unit, lockstep)

    def _run_unlocked(
        self, executor, jobs, desc: str, unit: str, lockstep: int
    ) -> dict[str, JobResult]:
        wanted = [j.job_id for j in jobs]
        sizes = {j.job_id: len(getattr(j, "episodes", ())) or 1 for j in jobs}
        bar = tqdm(total=sum(sizes.values()), desc=desc, unit=unit, leave=False, dynamic_ncols=True)

        def on_event(kind: str, job_id: str, data: dict) -> None:
            if kind == "finished" and job_id in wanted_set:
                bar.update(sizes[job_id])
            elif kind == "retry":
                tqdm.write(f"{desc}: retrying {job_id}: {data.get('reason')}")

        wanted_set = set(wanted)
        if lockstep:  # rollouts, K per worker in lockstep, free slots refilled from one queue
            executor.submit_lockstep(jobs, lockstep)
        else:
            executor.submit_all(jobs)
        results = executor.gather(on_event)
        bar.update(bar.total - bar.n)  # dead-worker results emit no "finished"
        bar.close()
        return {job_id: results[job_id] for job_id in wanted}

    def close(self) -> None:
        for ex in (self._training_executor, self._render_executor, self._executor):
            if ex is not None:
                ex.close()
        self._executor = self._render_executor = self._training_executor = None
