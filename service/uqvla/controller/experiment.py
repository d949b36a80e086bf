"""One experiment folder: pool, pretraining, every arm x seed run, the failure rollouts, reports.

<root>/config.json                       the validated config (a rerun must match it)
<root>/pool/<candidate>.npz              candidate observations, rendered once
<root>/pretrain/d_pre, ensembles/...     D_pre and Pi_0 per (seed, M), shared by the arms
<root>/runs/<arm>-seed<s>/round_XXX/manifest.json, d_new/, ensembles/round_XXX/
<root>/failure/<arm>-seed<s>.json        final-policy rollouts with per-decision scores
<root>/paraphrase/<arm>-seed<s>.json     the final policy under each instruction variant
<root>/report.md, report.json, plots/*.png
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

from uqvla.controller.atomic import read_json, write_json
from uqvla.controller.config import ExperimentConfig, config_matches, config_to_json
from uqvla.controller.datasets import published_keys
from uqvla.controller.failure_calibration import collect_calibration
from uqvla.controller.final_policy import final_policy, rollout_row
from uqvla.controller.paraphrase import check_variants, paraphrase_rollouts
from uqvla.controller.reports import write_reports
from uqvla.controller.rnd_oe import ensure_rnd
from uqvla.controller.rounds import manifest_path, run_arms, run_name
from uqvla.controller.service_link import ServiceLink
from uqvla.controller.smolvla_policy import check_policy_checkpoint
from uqvla.controller.stages import Context, num_init_states, raise_failures, rollout_jobs
from uqvla.controller.workers import Workers, stable_seed, training_preload
from uqvla_client.atomic import atomic_write_text

log = logging.getLogger("uqvla.controller")


def _check_config(root: Path, config: ExperimentConfig) -> None:
    """A rerun continues the folder only with the same config (else results would mix)."""
    path = root / "config.json"
    text = config_to_json(config)
    if path.is_file():
        if not config_matches(path.read_text(), config):
            raise ValueError(
                f"config: {root} was started with a different config ({path}); "
                "use a new --out folder or the original config"
            )
    else:
        atomic_write_text(path, text)


def run_experiment(
    config: ExperimentConfig,
    root: str | Path,
    *,
    wait_for_operator: bool = False,
    operator_poll_s: float = 5.0,
    operator_timeout_s: float | None = None,
    keep_serving: bool = False,
) -> Path:
    """Run (or resume) every stage the config asks for; returns the report path."""
    check_policy_checkpoint(config)  # SmolVLA: a missing checkpoint fails before any work
    root = Path(root).absolute()
    check_variants(config)  # a paraphrase variant a task lacks fails before the folder exists
    root.mkdir(parents=True, exist_ok=True)
    _check_config(root, config)
    config.init_ranges(num_init_states(config))  # fail early if the init-state budget is short
    ctx = Context(
        config,
        root,
        ServiceLink(
            config.service,
            root / "service.sqlite",
            dashboard_runs_dir=root / "runs" / run_name(config.arms[0], config.seeds[0]),
        ),
        Workers(
            config.executor,
            training_workers=max(map(config.members_of, config.arms)),
            parallel_training=config.training.parallel_members,
            training_preload=training_preload(config.policy.kind),
        ),
        wait_for_operator=wait_for_operator,
        operator_poll_s=operator_poll_s,
        operator_timeout_s=operator_timeout_s,
    )
    start = time.perf_counter()
    try:
        for seed in config.seeds:
            run_arms(ctx, seed)
            if "failure" in config.experiments:
                failure_rollouts(ctx, seed)
            if "paraphrase" in config.experiments:
                paraphrase_rollouts(ctx, seed)
        report = write_reports(root)
        state = read_json(root / "status.json", {})
        state.update(
            {
                "finished": True,
                "last_wall_s": time.perf_counter() - start,
                "service": ctx.link.http_url,
            }
        )
        write_json(root / "status.json", state)
        print(f"report: {report}")
        print(f"service: {ctx.link.http_url}  (dashboard: {ctx.link.http_url}/dashboard)")
        if keep_serving and ctx.link.embedded:
            print("serving the final ensemble until Ctrl-C")
            try:
                while True:
                    time.sleep(3600)
            except KeyboardInterrupt:
                pass
        return report
    finally:
        ctx.workers.close()
        ctx.link.close()


def failure_rollouts(ctx: Context, seed: int) -> Path:
    """Calibration + test rollouts of the final policy, every estimator scored per decision.

    Calibration collects until each task has N successes (bounded; uqvla.controller.
    failure_calibration), from its own init states; the test rollouts start at the evaluation
    states. The file records every rollout, which calibration rollouts set the thresholds
    ("used") and each task's calibration status (short tasks are reported, not used).
    """
    cfg = ctx.config
    fc = cfg.failure
    final = final_policy(ctx, fc.arm, seed)
    run, ens_dir, version = final.run, final.ensemble_dir, final.version
    out = ctx.root / "failure" / f"{run}.json"
    if out.is_file():
        return out
    wants_rnd = "rnd_oe" in fc.estimators
    if wants_rnd:  # fitted on this ensemble's own training data
        ensure_rnd(ens_dir, _training_sources(ctx, run), stable_seed("rnd", seed) % (2**31))
    # the last round's evaluation may serve this version already, loaded without the predictor
    ctx.link.serve(ens_dir, version, force=wants_rnd)
    ranges = cfg.init_ranges(num_init_states(cfg))
    tag = f"fd-{version}"

    def rows(jobs: list, part: str) -> list[dict]:
        results = ctx.workers.run(jobs, f"failure {part}")
        raise_failures(results, f"failure {part}")
        return [rollout_row(r, fc.estimators) for r in results.values()]

    def calibration_wave(pairs: list[tuple[str, int]]) -> list[dict]:
        by_task: dict[str, list[int]] = {}
        for task, init in pairs:
            by_task.setdefault(task, []).append(init)
        jobs = [
            job
            for task, inits in by_task.items()
            for job in rollout_jobs(
                ctx, tag, inits, mode="calibrate", estimators=fc.estimators, tasks=[task]
            )
        ]
        return rows(jobs, "failure_calibration")

    calibration, status = collect_calibration(
        cfg.target_tasks, ranges["failure_calibration"], fc.calibration_successes, calibration_wave
    )
    # A task whose calibration missed N successes is left out of every metric (report_failure),
    # so its test rollouts would be simulated for nothing: only calibrated tasks are tested.
    calibrated = [task for task in cfg.target_tasks if status[task]["reached"]]
    test_jobs = rollout_jobs(
        ctx,
        tag,
        ranges["failure_test"],
        mode="evaluate",
        estimators=fc.estimators,
        tasks=calibrated,
    )
    test = rows(test_jobs, "failure_test") if test_jobs else []
    write_json(
        out,
        {
            "run": run,
            "ensemble_version": version,
            "calibration_status": status,
            "failure_calibration": calibration,
            "failure_test": test,
        },
    )
    return out


def _training_sources(ctx: Context, run: str) -> list[dict]:
    """What the run's final ensemble was trained on: all of D_pre and its D_new demos."""
    d_pre = ctx.root / "pretrain" / "d_pre"
    final = read_json(manifest_path(ctx.root, run, ctx.config.rounds))
    return [
        {"root": str(d_pre), "keys": sorted(published_keys(d_pre, "demo_id")), "column": "demo_id"},
        {
            "root": str(ctx.root / "runs" / run / "d_new"),
            "keys": list(final["training"]["query_ids"]),
            "column": "query_id",
        },
    ]
