"""Algorithm 1: pretrain Pi_0, then per round select -> collect -> fine-tune -> evaluate.

Every stage's result is written into the round's manifest (atomically) as soon as it is
durable, with the stage name in ``stages_done``; a rerun of the same command reads the
manifests and continues at the first stage not done. Demonstrations are keyed by query id
(the LeRobot episode's ``query_id`` column), so a resumed collection skips the ones already
published and never records one twice; selection, training and rollouts are seeded, so a
resumed run reaches the same selections as an uninterrupted one.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter
from collections.abc import Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

from tqdm.auto import tqdm

from uqvla.controller import checkpoints
from uqvla.controller.amf import acquired_embeddings
from uqvla.controller.atomic import read_json, write_json
from uqvla.controller.config import ArmConfig, ExperimentConfig
from uqvla.controller.datasets import published_keys
from uqvla.controller.ensemble_sizes import ensemble_size_scores
from uqvla.controller.laplace_rows import laplace_scores
from uqvla.controller.pool import Candidate, pool_candidates
from uqvla.controller.stages import (
    Context,
    DemoSpec,
    demo_jobs,
    ensure_pool,
    evaluate_and_score,
    num_init_states,
    raise_failures,
    render_pool,
    score_pool,
)
from uqvla.controller.training import finetune, pretrain
from uqvla.controller.workers import stable_seed
from uqvla.round_manifest import (
    MANIFEST_FORMAT,
    SCHEMA,
    STAGES,
    Collection,
    RoundManifest,
    SelectedQuery,
    Selection,
)
from uqvla_sim.runner import safe_id

log = logging.getLogger("uqvla.controller")


def run_name(arm: ArmConfig, seed: int) -> str:
    return f"{arm.name}-seed{seed}"


def manifest_path(root: Path, run: str, r: int) -> Path:
    """The round's manifest; it exists only once the round is done (the dashboard's rule)."""
    return root / "runs" / run / f"round_{r:03d}" / "manifest.json"


def partial_path(root: Path, run: str, r: int) -> Path:
    """The round's manifest while it is in progress (stage markers + finished stages)."""
    return root / "runs" / run / f"round_{r:03d}" / "manifest.partial.json"


def candidates(ctx: Context) -> list[Candidate]:
    ranges = ctx.config.init_ranges(num_init_states(ctx.config))
    return pool_candidates(list(ctx.config.target_tasks), ranges["pool"])


def _uncertainty_fields(scored: dict, estimator: str = "vfd") -> tuple[dict, dict]:
    """(per-task U_k of ``estimator``, every estimator's per-task U_k)."""
    ts = scored["task_scores"]
    return ts.get(estimator, ts["vfd"]), ts


def _score_estimators(ctx: Context, arm: ArmConfig | None = None) -> list[str]:
    """VFD, the arm's estimator (None: every arm's) and, for calibration, all estimators."""
    ests = ["vfd"]
    for a in [arm] if arm is not None else list(ctx.config.arms):
        if a.estimator not in ests:
            ests.append(a.estimator)
    if "calibration" in ctx.config.experiments:
        ests += [e for e in ctx.config.calibration_estimators if e not in ests]
    return ests


# ---- pretraining (shared by every arm of a seed) --------------------------------------------


@dataclass
class Pretrained:
    ensemble_dir: Path
    version: str
    d_pre: Path
    demo_ids: list[str]
    state_path: Path  # the pretraining's state file, where round 0's results are kept
    round0: dict | None  # evaluation + pool uncertainty of Pi_0; None: not evaluated yet


def _excluded(cfg: ExperimentConfig, arm: ArmConfig, previous: list[str], pool: int) -> list[str]:
    """Earlier picks the round may not pick again.

    exclude_previous: all of them. Diversity continues one k-center ranking across rounds, so
    it excludes its earlier picks too; once fewer than n_e candidates would be left, only the
    most recent (pool - n_e) distinct picks stay excluded and the oldest become eligible again.
    """
    if cfg.exclude_previous:
        return sorted(set(previous))
    if arm.strategy != "diversity":
        return []
    recent: list[str] = []
    for cid in reversed(previous):
        if cid not in recent:
            recent.append(cid)
    return sorted(recent[: pool - cfg.queries_per_round])


def pretrain_stage(
    ctx: Context, seed: int, members: int, *, defer_round0: bool = False
) -> Pretrained:
    """D_pre, the pretrained ensemble Pi_0 and (unless ``defer_round0``) its round 0."""
    cfg = ctx.config
    base = ctx.root / "pretrain"
    d_pre = base / "d_pre"
    ranges = cfg.init_ranges(num_init_states(cfg))
    specs = [
        DemoSpec(safe_id(f"pre-{t}-{i}"), t, i, stable_seed("pre", t, i))
        for t in cfg.pretrain_tasks
        for i in range(cfg.pretrain_demos_per_task)
    ] + [
        DemoSpec(safe_id(f"pre-{t}-{i}"), t, i, stable_seed("pre", t, i))
        for t in cfg.target_tasks
        for i in ranges["pretrain"]
    ]
    have = published_keys(d_pre, "demo_id")
    jobs = demo_jobs(ctx, [s for s in specs if s.demo_id not in have], d_pre)
    if jobs:
        results = ctx.workers.run(jobs, "D_pre demos")
        raise_failures(results, "D_pre demos", allow=("EXPERT_FAILED",))
    have = published_keys(d_pre, "demo_id")
    demo_ids = [s.demo_id for s in specs if s.demo_id in have]
    if not demo_ids:
        raise RuntimeError("D_pre: no demonstration succeeded")
    tag = f"pre-s{seed}-m{members}"
    ens_dir = base / "ensembles" / tag
    state_path = base / f"{tag}.json"
    state = read_json(state_path, {})
    if "training" not in state:
        # The pool's renders need no ensemble: with overlap_pool_renders the sim workers render
        # it while the members train (on the training processes or in this one).
        with ThreadPoolExecutor(1, thread_name_prefix="pool-renders") as renders:
            rendered = (
                renders.submit(render_pool, ctx, candidates(ctx))
                if cfg.executor.overlap_pool_renders
                else None
            )
            state["training"] = pretrain(
                cfg,
                {"root": str(d_pre), "keys": demo_ids, "column": "demo_id"},
                ens_dir,
                tag,
                seed,
                members,
                run=ctx.workers.run_training,
            )
            if rendered is not None:
                rendered.result()  # a failed render raises here (a failed pretraining first)
        state["demo_ids"] = demo_ids
        write_json(state_path, state)
    pre = Pretrained(ens_dir, tag, d_pre, state["demo_ids"], state_path, state.get("round0"))
    if pre.round0 is None:
        cands = candidates(ctx)
        # The pool first (unless rendered while the members trained, when nothing is left to
        # render): its renders build rendering envs, which the evaluation's envs then replace
        # in the workers' caches. Rendered after the evaluation, they evicted envs that the
        # next rounds' rollouts and demonstrations rebuilt (7 of 60 rollouts in
        # bench/study.py's K = 4 run). Nothing here depends on the order.
        render_pool(ctx, cands)
        if defer_round0:
            # The arms' first selections read Pi_0's pool scores only: score the pool now (it
            # fills the service's cache) and leave the rollouts to evaluate_round0, which runs
            # beside the arms' first rounds.
            with ctx.service_lease.hold(tag):
                ctx.link.serve(ens_dir, tag)
                score_pool(ctx, cands, _score_estimators(ctx), tag)
        else:
            pre.round0 = evaluate_round0(ctx, pre)
    return pre


def evaluate_round0(
    ctx: Context,
    pre: Pretrained,
    after: Sequence[threading.Event] = (),
    leased: threading.Event | None = None,
) -> dict:
    """Round 0 of every arm: Pi_0's evaluation and pool uncertainty, kept in the pretraining's
    state file.

    Concurrent chains (``run_arms``) start it before the arms: it holds the service's lease on
    Pi_0 from the start (``leased`` says when), which the arms' first selections share and
    every later version waits for, and its rollouts wait for ``after`` (each arm's first
    demonstrations), so they run while the members train on those.
    """
    cands = candidates(ctx)
    with ctx.service_lease.hold(pre.version):
        if leased is not None:
            leased.set()
        for event in after:
            event.wait()
        ev, scored = evaluate_and_score(
            ctx, pre.ensemble_dir, pre.version, pre.version, cands, _score_estimators(ctx)
        )
    per_task, every = _uncertainty_fields(scored)
    every = every | ensemble_size_scores(ctx, pre.ensemble_dir, cands)
    every = every | laplace_scores(ctx, pre.ensemble_dir, [pre.d_pre], cands)
    round0 = {"evaluation": ev, "per_task_uncertainty": per_task, "uncertainty": every}
    state = read_json(pre.state_path, {})
    state["round0"] = round0
    write_json(pre.state_path, state)
    return round0


# ---- the arms of one seed ---------------------------------------------------------------------


def run_arms(ctx: Context, seed: int) -> dict[str, list[RoundManifest]]:
    """Every arm of ``seed`` after its (shared) pretraining; arm name -> its manifests.

    With ``executor.overlap_arms`` the arms run as concurrent chains once Pi_0 exists: they
    share nothing but the service (one version at a time: ``ctx.service_lease``) and the
    executors (one stage's jobs at a time each), so one arm's rollouts run while another's
    members train, and every chain computes exactly what it would alone. Round 0's rollouts
    are one more chain (``evaluate_round0``) when every arm shares one Pi_0: the arms' first
    selections need only its pool scores, so the rollouts run after the arms' first
    demonstrations, while the members train on them.
    """
    cfg = ctx.config
    pretrained: dict[int, Pretrained] = {}
    if not cfg.executor.overlap_arms or len(cfg.arms) == 1:
        out = {}
        for arm in cfg.arms:
            m = cfg.members_of(arm)
            if m not in pretrained:
                pretrained[m] = pretrain_stage(ctx, seed, m)
            out[arm.name] = run_arm(ctx, arm, seed, pretrained[m])
        return out

    # Several Pi_0 (arms of different ensemble sizes) keep round 0 before the arms: a deferred
    # round 0 holds its Pi_0's lease until its own arms have collected, which would hold up
    # the arms of the other Pi_0 before their first selection.
    one_pi0 = len({cfg.members_of(arm) for arm in cfg.arms}) == 1
    for arm in cfg.arms:
        m = cfg.members_of(arm)
        if m not in pretrained:
            pretrained[m] = pretrain_stage(ctx, seed, m, defer_round0=one_pi0)
    first_demos = {arm.name: threading.Event() for arm in cfg.arms}
    with ThreadPoolExecutor(len(cfg.arms) + 1, thread_name_prefix="chain") as chains:
        round0 = None
        pre = next(iter(pretrained.values())) if one_pi0 else None
        if pre is not None and pre.round0 is None:
            leased = threading.Event()
            round0 = chains.submit(evaluate_round0, ctx, pre, list(first_demos.values()), leased)
            while not leased.wait(0.1):  # the lease on Pi_0 first, so no arm can take another
                if round0.done():
                    round0.result()  # raises what stopped it
        futures = {
            arm.name: chains.submit(
                run_arm,
                ctx,
                arm,
                seed,
                pretrained[cfg.members_of(arm)],
                round0,
                first_demos[arm.name],
            )
            for arm in cfg.arms
        }
        out = {name: f.result() for name, f in futures.items()}
        if round0 is not None:
            round0.result()
        return out


# ---- one arm x seed: the rounds --------------------------------------------------------------


def run_arm(
    ctx: Context,
    arm: ArmConfig,
    seed: int,
    pre: Pretrained,
    round0: Future | None = None,
    first_demos: threading.Event | None = None,
) -> list[RoundManifest]:
    """The arm's rounds. ``round0``: round 0's results when ``pre`` has none yet (its manifest
    is written once they exist); ``first_demos`` is set once round 1's demonstrations are in
    (or the arm stops), which is what round 0's deferred rollouts wait for."""
    try:
        return _rounds(ctx, arm, seed, pre, round0, first_demos)
    finally:
        if first_demos is not None:
            first_demos.set()  # an arm that failed must not leave round 0 waiting


def _round0_manifest(
    ctx: Context, run: str, arm: ArmConfig, seed: int, pre: Pretrained, r0: dict
) -> RoundManifest:
    m0_path = manifest_path(ctx.root, run, 0)
    if not m0_path.is_file():
        m0 = _base_manifest(ctx.config.name, run, arm, seed, 0)
        m0.stages_done = list(STAGES)
        m0.stage = "done"
        m0.evaluation = r0["evaluation"]
        m0.per_task_success = r0["evaluation"]["per_task_success"]
        m0.macro_success = r0["evaluation"]["macro_success"]
        m0.per_task_uncertainty = r0["uncertainty"].get(arm.estimator, r0["per_task_uncertainty"])
        m0.uncertainty = r0["uncertainty"]
        m0.ensemble_version = pre.version
        m0.num_demos = 0
        m0.versions = {"ensemble": pre.version}
        write_json(m0_path, m0.to_json())
    return RoundManifest.load(m0_path)


def _rounds(
    ctx: Context,
    arm: ArmConfig,
    seed: int,
    pre: Pretrained,
    round0: Future | None,
    first_demos: threading.Event | None,
) -> list[RoundManifest]:
    cfg = ctx.config
    run = run_name(arm, seed)
    run_dir = ctx.root / "runs" / run
    d_new = run_dir / "d_new"
    cands = candidates(ctx)
    if pre.round0 is None and round0 is None:
        raise RuntimeError(f"{run}: round 0 of {pre.version} was neither run nor started")
    ready = pre.round0 if pre.round0 is not None else round0.result() if round0.done() else None
    # manifests[0] is round 0's; while its rollouts still run, its file is written the moment
    # they finish (for the dashboard), and the list gets it after the arm's last round
    manifests = [_round0_manifest(ctx, run, arm, seed, pre, ready) if ready else None]
    if ready is None:

        def write_round0(done: Future) -> None:
            if done.exception() is None:
                _round0_manifest(ctx, run, arm, seed, pre, done.result())

        round0.add_done_callback(write_round0)
    prev_dir, prev_version = pre.ensemble_dir, pre.version
    for r in range(1, cfg.rounds + 1):
        path = manifest_path(ctx.root, run, r)
        partial = partial_path(ctx.root, run, r)
        m = (
            RoundManifest.load(path)
            if path.is_file()
            else RoundManifest.load(partial)
            if partial.is_file()
            else _base_manifest(cfg.name, run, arm, seed, r)
        )
        done = set(m.stages_done)
        ens_dir = run_dir / "ensembles" / f"round_{r:03d}"
        version = f"{run}-r{r:03d}"

        def save(stage: str, m=m, path=path, partial=partial, done=done, r=r) -> None:
            checkpoints.reached(f"{stage}-unsaved", run, r)  # work done, marker not yet written
            done.add(stage)
            m.stages_done = [s for s in STAGES if s in done]
            m.stage = "done" if len(done) == len(STAGES) else stage
            if m.done:
                m.created_at = datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
                write_json(path, m.to_json())
                partial.unlink(missing_ok=True)
            else:
                write_json(partial, m.to_json())
            checkpoints.reached(stage, run, r)

        if "select" not in done:
            previous = [q.candidate_id for mm in manifests[1:] for q in mm.selection.queries]
            demos = None
            if arm.strategy == "amf":  # embeds D_new under prev_dir: the selecting ensemble
                t_amf = time.perf_counter()
                demos = acquired_embeddings(
                    prev_dir, d_new, _collected(manifests), stable_seed("amf", seed, r) % (2**31)
                )
                amf_s = time.perf_counter() - t_amf
            with ctx.service_lease.hold(prev_version):  # served until the queries are in
                t0 = time.perf_counter()  # the stage's own time, not the wait for the service
                ctx.link.serve(prev_dir, prev_version)
                render_pool(ctx, cands)
                ensure_pool(ctx, cands)
                sel = ctx.link.client.select_queries(
                    ctx.pool_id,
                    cfg.queries_per_round,
                    tau=arm.tau,
                    seed=stable_seed("select", seed, r) % (2**31),
                    strategy=arm.strategy,
                    estimator=arm.estimator,
                    exclude_candidate_ids=_excluded(cfg, arm, previous, len(cands)),
                    commit=True,
                    demo_embeddings=demos,
                )
            m.selection = Selection(
                batch_id=sel.get("batch_id", ""),
                ensemble_version=sel.get("ensemble_version", ""),
                scores_cached=bool(sel.get("scores_cached", False)),
                diversity_features=sel.get("diversity_features", ""),
                strategy=arm.strategy,
                estimator=arm.estimator,
                tau=arm.tau,
                queries=[
                    SelectedQuery(
                        query_id=q["query_id"],
                        candidate_id=q["candidate_id"],
                        task_id=q["task_id"],
                        init_state_id=int(q["init_state_id"]),
                        score=float(q.get("score", 0.0)),
                        instruction=q.get("instruction", ""),
                    )
                    for q in sel.get("queries", [])
                ],
                task_scores=dict(sel.get("task_scores", {})),
                task_weights=dict(sel.get("task_weights", {})),
            )
            m.versions["selected_with"] = prev_version
            m.timings["select_s"] = time.perf_counter() - t0
            if demos is not None:
                m.timings["select_s"] += amf_s
                m.selection.amf_demos = {t: len(v) for t, v in sorted(demos.items())}
            save("select")

        if "collect" not in done:
            t0 = time.perf_counter()
            m.collection = _collect(ctx, m.selection.queries, d_new, run, r, seed)
            m.timings["collect_s"] = time.perf_counter() - t0
            save("collect")
        if first_demos is not None:
            first_demos.set()  # round 0's deferred rollouts may start: the members train now

        if "train" not in done:
            keys = [
                q.query_id
                for mm in [*manifests[1:], m]
                for q in mm.selection.queries
                if q.query_id in set(mm.collection.collected)
            ]
            found = published_keys(d_new) & set(keys)
            if len(found) != len(keys):
                raise RuntimeError(
                    f"D_new {d_new}: demonstrations {sorted(set(keys) - found)} vanished"
                )
            m.training = finetune(
                cfg,
                prev_dir,
                {"root": str(pre.d_pre), "keys": pre.demo_ids, "column": "demo_id"},
                {"root": str(d_new), "keys": keys, "column": "query_id"} if keys else None,
                ens_dir,
                version,
                stable_seed("train", seed, r) % (2**31),
                run=ctx.workers.run_training,
            ) | {"query_ids": keys}
            m.versions["ensemble"] = version
            m.timings["train_s"] = m.training["seconds"]
            save("train")

        if "evaluate" not in done:
            with ctx.service_lease.hold(version):  # rollouts and pool scores of this version
                t0 = time.perf_counter()
                ev, scored = evaluate_and_score(
                    ctx, ens_dir, version, version, cands, _score_estimators(ctx, arm)
                )
                m.timings["evaluate_s"] = time.perf_counter() - t0
            m.evaluation = ev
            m.per_task_success = ev["per_task_success"]
            m.macro_success = ev["macro_success"]
            m.per_task_uncertainty, m.uncertainty = _uncertainty_fields(scored, arm.estimator)
            m.uncertainty = m.uncertainty | ensemble_size_scores(ctx, ens_dir, cands)
            trained_on = [pre.d_pre, d_new] if published_keys(d_new) else [pre.d_pre]
            m.uncertainty = m.uncertainty | laplace_scores(ctx, ens_dir, trained_on, cands)
            m.ensemble_version = version
            m.num_demos = len(m.collection.collected)
            save("evaluate")
            _log_round(run, r, cfg.rounds, m)

        manifests.append(m)
        prev_dir, prev_version = ens_dir, version
    if manifests[0] is None:
        manifests[0] = _round0_manifest(ctx, run, arm, seed, pre, round0.result())
    return manifests


def _collected(manifests: list[RoundManifest]) -> list[dict]:
    """The queries of the finished rounds whose demonstration was collected, in order."""
    out = []
    for mm in manifests[1:]:
        collected = set(mm.collection.collected if mm.collection else ())
        out += [q.model_dump() for q in mm.selection.queries if q.query_id in collected]
    return out


def _base_manifest(experiment: str, run: str, arm: ArmConfig, seed: int, r: int) -> RoundManifest:
    """The keys every round starts with (uqvla.round_manifest); the stages add the others."""
    return RoundManifest(
        format=MANIFEST_FORMAT,
        schema=SCHEMA,
        experiment=experiment,
        run=run,
        arm=arm.model_dump(mode="json"),
        seed=seed,
        round=r,
        strategy=arm.strategy,
        estimator=arm.estimator,
        tau=arm.tau,
        stage="",
        stages_done=[],
        timings={},
        versions={},
    )


def _collect(
    ctx: Context, queries: list[SelectedQuery], d_new: Path, run: str, r: int, seed: int
) -> Collection:
    """Demonstrations from exactly the selected initial states, keyed by query id."""
    have = published_keys(d_new)
    todo = [q for q in queries if q.query_id not in have]
    if ctx.wait_for_operator:
        as_dicts = [q.model_dump() for q in queries]
        # Machine-readable instructions for the operator's recording tool.
        write_json(
            partial_path(ctx.root, run, r).with_name("operator_queries.json"),
            {
                "service": ctx.link.address,
                "pool_id": ctx.pool_id,
                "dataset": str(d_new),
                "queries": as_dicts,
            },
        )
        print(
            f"service: {ctx.link.address} (record with e.g. `uqvla-sim collect --from-queries "
            f"--service {ctx.link.address} --pool-id {ctx.pool_id} --dataset {d_new}`)"
        )
        wait_for_operator(as_dicts, d_new, ctx.operator_poll_s, ctx.operator_timeout_s)
    elif todo:
        specs = [
            DemoSpec(
                demo_id=q.query_id,
                task_id=q.task_id,
                init_state_id=q.init_state_id,
                expert_seed=stable_seed("demo", seed, r, i),
                query_index=i,
                query_id=q.query_id,
            )
            for i, q in enumerate(queries)
            if q.query_id not in have
        ]
        jobs = demo_jobs(ctx, specs, d_new, service=ctx.link.address)
        # A hook at "collect-partial" (the resume test) needs one demo published, the rest not.
        first = 1 if checkpoints.wants("collect-partial", run, r) else len(jobs)
        for part in (jobs[:first], jobs[first:]):
            results = ctx.workers.run(part, f"{run} r{r} demos")
            raise_failures(results, f"{run} round {r} demos", allow=("EXPERT_FAILED",))
            checkpoints.reached("collect-partial", run, r)
    have = published_keys(d_new)
    return Collection(
        collected=[q.query_id for q in queries if q.query_id in have],
        missing=[q.query_id for q in queries if q.query_id not in have],
        dataset=str(d_new),
    )


def wait_for_operator(
    queries: list[dict], d_new: Path, poll_s: float = 5.0, timeout_s: float | None = None
) -> None:
    """Operator mode: print the queries, then poll D_new until every one has an episode."""
    print(f"\nwaiting for the operator: record {len(queries)} demonstrations into {d_new}")
    print("(LeRobotDataset episodes whose episode metadata carries the query id)")
    for q in queries:
        print(
            f"  query {q['query_id']}  {q['task_id']}  init state {q['init_state_id']}  '{q['instruction']}'"
        )
    start = time.monotonic()
    while True:
        have = published_keys(d_new)
        left = [q for q in queries if q["query_id"] not in have]
        if not left:
            return
        if timeout_s is not None and time.monotonic() - start > timeout_s:
            raise TimeoutError(
                f"operator: {len(left)} queries still unrecorded after {timeout_s} s"
            )
        time.sleep(poll_s)


def _log_round(run: str, r: int, rounds: int, m: RoundManifest) -> None:
    picks = Counter(q.task_id.split("/")[-1] for q in m.selection.queries)
    sr = " ".join(f"{t.split('/')[-1]}={v:.2f}" for t, v in m.per_task_success.items())
    msg = (
        f"[{run}] round {r}/{rounds}: selected {dict(picks)}, "
        f"collected {len(m.collection.collected)}/{len(m.selection.queries)}, "
        f"trained {m.training.get('steps', 0)} steps in {m.training['seconds']:.0f}s, "
        f"macro SR {m.macro_success:.3f} ({sr})"
    )
    tqdm.write(msg)  # one line per round, printed above any progress bar
