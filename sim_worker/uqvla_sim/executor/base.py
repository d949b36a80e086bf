"""The executor interface: submit jobs, gather results keyed by job id.

Guarantees every executor gives:
- one result per job id, whatever happens to workers (duplicates are dropped);
- a worker that dies mid-job gets its job retried ``max_retries`` times (default once) on a
  different worker process; after that the job fails with a record naming the deaths;
- a job-level failure (service unavailable after backoff, an expert that failed, a bad task id)
  is a ``JobResult`` with status "failed" and an error record, never an exception here.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable

from uqvla_sim.jobs import EpisodeJob, JobResult

# (kind, job_id, data): kinds "started", "decision", "step", "finished", "retry", "failed".
EventCallback = Callable[[str, str, dict], None]


class Executor(ABC):
    def __init__(self) -> None:
        self._submitted: dict[str, EpisodeJob] = {}

    def submit(self, job: EpisodeJob) -> str:
        if job.job_id in self._submitted:
            raise ValueError(f"job_id: {job.job_id!r} was already submitted")
        self._submitted[job.job_id] = job
        self._enqueue(job)
        return job.job_id

    def submit_all(self, jobs: Iterable[EpisodeJob]) -> list[str]:
        return [self.submit(job) for job in jobs]

    @abstractmethod
    def _enqueue(self, job: EpisodeJob) -> None: ...

    @abstractmethod
    def gather(self, on_event: EventCallback | None = None) -> dict[str, JobResult]:
        """Block until every submitted job has a result; returns {job_id: JobResult}."""

    def run(
        self, jobs: Iterable[EpisodeJob], on_event: EventCallback | None = None
    ) -> dict[str, JobResult]:
        self.submit_all(jobs)
        return self.gather(on_event)

    @abstractmethod
    def close(self) -> None: ...

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def dead_worker_result(job: EpisodeJob, deaths: list[str]) -> JobResult:
    return JobResult(
        job.job_id,
        "failed",
        task_id=job.task_id,
        attempts=len(deaths),
        error={
            "type": "WorkerDied",
            "code": "WORKER_DIED",
            "message": f"the worker died on every attempt: {'; '.join(deaths)}",
        },
    )
