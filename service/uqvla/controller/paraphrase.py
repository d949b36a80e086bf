"""The paraphrase ablation (the paper's ``language_variation``): the final policy of one arm
under each instruction variant of every target task.

Per variant k (0 = the canonical instruction, 1.. = the suite's paraphrases, ``TaskSpec.
instructions``): rollouts from the evaluation states with the same rollout seeds for every
variant (so variants differ only by the words), each decision's VFD recorded; and the pool's
candidates scored by the service with the instruction replaced (pool ``<name>-p<k>``, the same
initial observations), which is the task uncertainty U_k the calibration uses. Written to
``<root>/paraphrase/<arm>-seed<s>.json``; ``report_paraphrase`` reads it.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from uqvla.controller.atomic import write_json
from uqvla.controller.final_policy import final_policy, rollout_row
from uqvla.controller.pool import candidate_dicts
from uqvla.controller.rounds import candidates
from uqvla.controller.service_link import CALL_TIMEOUT_S
from uqvla.controller.stages import Context, num_init_states, raise_failures, rollout_jobs


def variant_instructions(config, k: int) -> dict[str, str]:
    """task -> its instruction variant k; a task without one fails naming the field."""
    from uqvla_sim.envs import get_task

    out = {}
    for task in config.target_tasks:
        texts = get_task(task).instructions
        if k >= len(texts):
            raise ValueError(
                f"paraphrase.variants: {task} has {len(texts)} instruction variants "
                f"(0..{len(texts) - 1}), asked for {k}"
            )
        out[task] = texts[k]
    return out


def check_variants(config) -> None:
    """Fail before any work when a variant index does not exist for some target task."""
    if config.paraphrase is not None:
        for k in config.paraphrase.variants:
            variant_instructions(config, k)


def _pool_scores(ctx: Context, cands, texts: dict[str, str], k: int, version: str) -> dict:
    """candidate -> VFD of its initial observation with the instruction of variant k."""
    client = ctx.link.client
    pool_id = f"{ctx.pool_id}-p{k}"
    try:
        registered = int(client.get_pool(pool_id).get("num_candidates", 0)) == len(cands)
    except Exception as exc:  # noqa: BLE001 - NOT_FOUND is the normal first case
        if getattr(exc, "code", "") != "NOT_FOUND":
            raise
        registered = False
    if not registered:
        rows = candidate_dicts(cands, ctx.pool_dir)
        for row in rows:
            row["observation"] = replace(row["observation"], instruction=texts[row["task_id"]])
        client.register_pool(pool_id, rows, texts, timeout=CALL_TIMEOUT_S)
    out = client.score_pool(pool_id, seed=0, estimators=[], timeout=CALL_TIMEOUT_S)
    if out["ensemble_version"] != version:
        raise RuntimeError(
            f"paraphrase pool {pool_id}: scored with {out['ensemble_version']!r}, "
            f"expected {version!r}"
        )
    return {c["candidate_id"]: float(c["scores"]["vfd"]) for c in out["candidates"]}


def paraphrase_rollouts(ctx: Context, seed: int) -> Path:
    """Every variant's rollouts and pool scores for the final ensemble of the chosen arm."""
    cfg = ctx.config
    pp = cfg.paraphrase
    final = final_policy(ctx, pp.arm, seed)
    run, ens_dir, version = final.run, final.ensemble_dir, final.version
    out = ctx.root / "paraphrase" / f"{run}.json"
    if out.is_file():
        return out
    inits = cfg.init_ranges(num_init_states(cfg))["paraphrase"]
    cands = candidates(ctx)
    variants = []
    for k in pp.variants:
        texts = variant_instructions(cfg, k)
        ctx.link.serve(ens_dir, version)
        scores = _pool_scores(ctx, cands, texts, k, version)
        jobs = rollout_jobs(ctx, f"pp{k}-{version}", inits, instructions=texts)
        results = ctx.workers.run(jobs, f"paraphrase P{k}")
        raise_failures(results, f"paraphrase P{k}")
        variants.append(
            {
                "variant": k,
                "instructions": texts,
                "candidate_vfd": {c.candidate_id: scores[c.candidate_id] for c in cands},
                "candidate_task": {c.candidate_id: c.task_id for c in cands},
                "rollouts": [rollout_row(r, ("vfd",)) for r in results.values()],
            }
        )
    write_json(out, {"run": run, "ensemble_version": version, "variants": variants})
    return out
