"""The work of each stage, shared by pretraining and the rounds: demos, rollouts, scoring."""

from __future__ import annotations

import time
from collections import defaultdict
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from uqvla.controller.config import ExperimentConfig
from uqvla.controller.pool import Candidate, candidate_dicts, missing_renders, render_job
from uqvla.controller.service_link import CALL_TIMEOUT_S, ServiceLink
from uqvla.controller.version_lease import VersionLease
from uqvla.controller.workers import Workers, stable_seed
from uqvla_sim.dataset import check_collect
from uqvla_sim.jobs import EpisodeJob, JobResult
from uqvla_sim.runner import RunnerConfig, safe_id


@dataclass
class Context:
    """What every stage needs: the config, the experiment folder, the service and workers."""

    config: ExperimentConfig
    root: Path
    link: ServiceLink
    workers: Workers
    wait_for_operator: bool = False
    operator_poll_s: float = 5.0
    operator_timeout_s: float | None = None
    # Held while a stage needs the service to serve one particular version (select,
    # evaluate + pool scoring): concurrent chains take turns on the one service, and share it
    # while they need the same version.
    service_lease: VersionLease = field(default_factory=VersionLease)

    @property
    def pool_id(self) -> str:
        return self.config.name

    @property
    def pool_dir(self) -> Path:
        return self.root / "pool"

    @property
    def render(self) -> bool:
        """Cameras are rendered only for a policy that reads them (low-dim: never; SmolVLA:
        always, every camera of the suite, which its checkpoint's image keys name)."""
        return self.config.policy.renders

    def instruction(self, task_id: str) -> str | None:
        """Language variation: the paraphrase named by evaluation.paraphrase (None = the env's)."""
        k = self.config.evaluation.paraphrase
        if not k:
            return None
        from uqvla_sim.envs import get_task

        variants = get_task(task_id).instructions
        if k >= len(variants):
            raise ValueError(
                f"evaluation.paraphrase: {task_id} has {len(variants)} instruction variants, "
                f"asked for index {k}"
            )
        return variants[k]


def raise_failures(results: dict[str, JobResult], what: str, allow: Sequence[str] = ()) -> None:
    bad = [r for r in results.values() if not r.ok and (r.error or {}).get("code") not in allow]
    if bad:
        e = bad[0].error or {}
        raise RuntimeError(
            f"{what}: {len(bad)} of {len(results)} jobs failed; first ({bad[0].job_id}): "
            f"{e.get('code')}: {e.get('message')}"
        )


# ---- pool ---------------------------------------------------------------------------------


def render_pool(ctx: Context, cands: list[Candidate]) -> None:
    todo = missing_renders(cands, ctx.pool_dir)
    jobs = [
        render_job(c, ctx.pool_dir, ctx.config.executor.camera_size, ctx.instruction(c.task_id))
        for c in todo
    ]
    raise_failures(ctx.workers.run(jobs, "render pool"), "render pool")


def ensure_pool(ctx: Context, cands: list[Candidate]) -> None:
    """Register the pool on the service unless it already holds exactly these candidates."""
    client = ctx.link.client
    try:
        info = client.get_pool(ctx.pool_id)
        if int(info.get("num_candidates", 0)) == len(cands):
            return
    except Exception as exc:  # noqa: BLE001 - NOT_FOUND is the normal first case
        if getattr(exc, "code", "") != "NOT_FOUND":
            raise
    instructions = {t: ctx.instruction(t) for t in {c.task_id for c in cands}}
    client.register_pool(
        ctx.pool_id,
        candidate_dicts(cands, ctx.pool_dir),
        {t: i for t, i in instructions.items() if i},
        timeout=CALL_TIMEOUT_S,
    )


def score_pool(
    ctx: Context, cands: list[Candidate], estimators: Sequence[str], version: str
) -> dict:
    """Every candidate scored with every estimator (candidate i with seed i); U_k per task.

    One ScorePool call on the service, embedded or remote: the scores also fill its pool
    cache, so the next round's selection on ``version`` (the ensemble the service serves)
    scores nothing again.
    """
    ensure_pool(ctx, cands)  # registered first, so the scores can fill its cache
    extra = [e for e in estimators if e != "vfd"]
    out = ctx.link.client.score_pool(ctx.pool_id, seed=0, estimators=extra, timeout=CALL_TIMEOUT_S)
    if out["ensemble_version"] != version:
        raise RuntimeError(
            f"score_pool: service scored with {out['ensemble_version']!r}, expected {version!r}"
        )
    served = [c["candidate_id"] for c in out["candidates"]]
    if served != [c.candidate_id for c in cands]:  # candidate i's seed depends on its position
        raise RuntimeError(f"pool {ctx.pool_id}: the service's candidates differ from the run's")
    per_candidate = {c["candidate_id"]: c["scores"] for c in out["candidates"]}
    rows = [per_candidate[c.candidate_id] for c in cands]
    by_task: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    for c, row in zip(cands, rows, strict=True):
        for est, val in row.items():
            by_task[est][c.task_id].append(val)
    task_means = {
        est: {t: float(np.mean(v)) for t, v in tasks.items()} for est, tasks in by_task.items()
    }
    return {"task_scores": task_means, "candidate_scores": per_candidate}


# ---- demonstrations -------------------------------------------------------------------------


@dataclass(frozen=True)
class DemoSpec:
    """One demonstration to collect: where the expert starts and under which key it is kept."""

    demo_id: str  # the job id and the episode's key: a retried job never adds a second episode
    task_id: str
    init_state_id: int
    expert_seed: int
    query_index: int = -1  # the query's index in its selection batch (-1: not a query)
    query_id: str = ""  # "": a D_pre demonstration, no query to mark recorded


def demo_jobs(
    ctx: Context, specs: Sequence[DemoSpec], root: Path, service: str = ""
) -> list[EpisodeJob]:
    """One collect job per spec; with ``service`` set, the worker marks each query recorded
    on the service after publishing its demonstration. Demonstrations that would not fit the
    dataset at ``root`` fail here, before simulating."""
    cfg = ctx.config
    check_collect(
        root, [s.task_id for s in specs], camera_size=cfg.executor.camera_size, render=ctx.render
    )
    return [
        EpisodeJob(
            job_id=s.demo_id,
            mode="collect",
            task_id=s.task_id,
            init_state_id=s.init_state_id,
            service=service if s.query_id else "",
            token=cfg.service.token,
            camera_size=cfg.executor.camera_size,
            runner=RunnerConfig(instruction=ctx.instruction(s.task_id), render=ctx.render),
            expert_seed=s.expert_seed,
            expert_attempts=cfg.expert_attempts,
            dataset_root=str(root),
            query_id=s.query_id,
            query_index=s.query_index,
        )
        for s in specs
    ]


# ---- rollouts -------------------------------------------------------------------------------


def rollout_jobs(
    ctx: Context,
    tag: str,
    init_ids: Sequence[int],
    *,
    mode: str = "evaluate",
    estimators: Sequence[str] = (),
    tasks: Sequence[str] | None = None,
    instructions: dict[str, str] | None = None,
) -> list[EpisodeJob]:
    """One rollout per (task, init state); ``tasks`` defaults to every target task.
    ``instructions``: task -> the instruction to give the policy instead of the run's."""
    cfg = ctx.config
    ev = cfg.evaluation
    return [
        EpisodeJob(
            job_id=safe_id(f"{mode}-{tag}-{task}-{init}"),
            mode=mode,
            task_id=task,
            init_state_id=init,
            service=ctx.link.address,
            token=cfg.service.token,
            camera_size=cfg.executor.camera_size,
            runner=RunnerConfig(
                execute_steps=ev.execute_steps,
                max_steps=ev.max_steps,
                # the same rollout seeds for every arm, so arms differ only by their policy
                seed=stable_seed("rollout", mode, task, init),
                estimators=tuple(e for e in estimators if e != "vfd"),
                instruction=(instructions or {}).get(task) or ctx.instruction(task),
                render=ctx.render,
            ),
        )
        for task in (cfg.target_tasks if tasks is None else tasks)
        for init in init_ids
    ]


def evaluate(ctx: Context, ensemble_dir: Path, version: str, tag: str) -> dict:
    """Rollouts of member 1 through the service; per-task and macro success."""
    cfg = ctx.config
    start = time.perf_counter()
    ctx.link.serve(ensemble_dir, version)
    ranges = cfg.init_ranges(num_init_states(cfg))
    results = ctx.workers.run(rollout_jobs(ctx, tag, ranges["eval"]), f"evaluate {tag}")
    raise_failures(results, f"evaluate {tag}")
    per_task: dict[str, list[bool]] = defaultdict(list)
    rollouts = []
    for r in results.values():
        per_task[r.task_id].append(bool(r.record.success))
        rollouts.append(r.record.summary())
    success = {t: float(np.mean(per_task[t])) for t in cfg.target_tasks}
    out = {
        "ensemble_version": version,
        "per_task_success": success,
        "macro_success": float(np.mean(list(success.values()))),
        "rollouts": rollouts,
        "seconds": time.perf_counter() - start,
    }
    return out


def evaluate_and_score(
    ctx: Context,
    ensemble_dir: Path,
    version: str,
    tag: str,
    cands: list[Candidate],
    estimators: Sequence[str],
) -> tuple[dict, dict]:
    """The evaluation of ``version`` and its pool scores: (``evaluate``, ``score_pool``).

    With ``executor.overlap_pool_scores`` the pool is scored while the rollouts run. After
    them, its passes (every calibration estimator, ~4.5 CPU s for 24 candidates in
    bench/study.py) ran on the service alone: one core idle, and another arm waiting for the
    service. Beside the rollouts they fill what the rollouts leave idle (the simulation between
    act calls, the batch that finishes last). The numbers do not change: the engine runs pool
    chunks as passes of their own (its pool group), so the pool is scored in the same passes
    as after the rollouts, and every observation has its own seed.
    """
    ctx.link.serve(ensemble_dir, version)  # both parts must see this version
    if not ctx.config.executor.overlap_pool_scores:
        evaluation = evaluate(ctx, ensemble_dir, version, tag)
        return evaluation, score_pool(ctx, cands, estimators, version)
    with ThreadPoolExecutor(1, thread_name_prefix="pool-scores") as scoring:
        scores = scoring.submit(score_pool, ctx, cands, estimators, version)
        evaluation = evaluate(ctx, ensemble_dir, version, tag)
        return evaluation, scores.result()


def num_init_states(cfg: ExperimentConfig) -> int:
    """The smallest stored init-state pool over the target tasks (the id budget per task)."""
    from uqvla_sim.envs import get_task

    return min(get_task(t).num_init_states for t in cfg.target_tasks)
