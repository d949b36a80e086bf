"""Selection and queries: SelectQueries (SAVE and the baselines), ListQueries, MarkQueryRecorded.

Pool scores come from the pool service (and its cache); the SQLite reads, the numpy part of
the selection and the diversity embeddings run on a worker thread, the scoring on the engine.
"""

from __future__ import annotations

import math
import uuid

import numpy as np

from uqvla.names import EPISODE_ESTIMATORS, STRATEGIES  # noqa: E402 - the one list (re-exported here for callers)
from uqvla.server.amf_request import demo_embeddings
from uqvla.server.diversity_features import diversity_embeddings
from uqvla.server.errors import FailedPrecondition, InvalidArgument, NotFound
from uqvla.server.models import utc_now
from uqvla.server.pool_service import PoolService
from uqvla.server.scoring import ESTIMATORS
from uqvla.server.service_context import ServiceContext, blocking, rpc
from uqvla.server.store import CandidateRow, PoolRow, QueryRow, row_message
from uqvla_client.v1 import uncertainty_pb2 as pb


class SelectionService:
    def __init__(self, ctx: ServiceContext, pools: PoolService) -> None:
        self.ctx = ctx
        self.pools = pools

    def _check(
        self, req: pb.SelectQueriesRequest
    ) -> tuple[PoolRow, str, str, list[CandidateRow], set[str]]:
        store = self.ctx.store
        pool = store.get_pool(req.pool_id)
        if pool is None:
            raise NotFound(f"no pool {req.pool_id!r}", field="pool_id")
        strategy = req.strategy or "save"
        if strategy not in STRATEGIES:
            raise InvalidArgument(
                f"must be one of {STRATEGIES}, got {strategy!r}", field="strategy"
            )
        estimator = req.estimator or "vfd"
        if estimator not in ESTIMATORS:
            raise InvalidArgument(
                f"unknown estimator {estimator!r}; available: {list(ESTIMATORS)}", field="estimator"
            )
        if estimator in EPISODE_ESTIMATORS:
            raise InvalidArgument(
                f"{estimator!r} compares consecutive decisions of an episode, it does not score "
                "a candidate",
                field="estimator",
            )
        if not math.isfinite(req.tau) or req.tau < 0:
            raise InvalidArgument(f"tau must be a finite number >= 0, got {req.tau}", field="tau")
        if req.seed < 0:  # numpy's own refusal would otherwise be blamed on "body"
            raise InvalidArgument(f"must be >= 0, got {req.seed}", field="seed")
        candidates = store.candidates(req.pool_id)
        by_id = {c.candidate_id: c for c in candidates}
        excluded = set(req.exclude_candidate_ids)
        for cid in excluded:
            if cid not in by_id:
                raise NotFound(
                    f"candidate {cid!r} is not in pool {req.pool_id!r}",
                    field="exclude_candidate_ids",
                )
        if req.exclude_previous:
            excluded |= set(store.previously_selected(req.pool_id))
        available = len(candidates) - len(excluded)
        if req.n < 1 or req.n > available:
            raise InvalidArgument(
                f"n={req.n} must be in 1..{available} (pool {req.pool_id!r} has {len(candidates)} "
                f"candidates, {len(excluded)} excluded)",
                field="n",
            )
        return pool, strategy, estimator, candidates, excluded

    def _select(self, req, pool, strategy, estimator, candidates, excluded, scores, version):
        """The numpy part: per-task score arrays, embeddings, the strategy, the query rows."""
        from uqvla.acquisition import select

        task_rows: dict[str, list[CandidateRow]] = {}
        for c in candidates:
            task_rows.setdefault(c.task_id, []).append(c)
        candidate_scores = {
            t: np.array([scores[c.candidate_id] for c in rows]) for t, rows in task_rows.items()
        }
        exclude = {
            t: [i for i, c in enumerate(rows) if c.candidate_id in excluded]
            for t, rows in task_rows.items()
        }
        embedded, features = None, ""
        try:
            if strategy == "diversity":
                members = self.ctx.models.require().members
                embedded, features = diversity_embeddings(task_rows, members)
        except ValueError:  # a pool stored before registration checked every camera
            raise FailedPrecondition(
                f"the candidates of pool {req.pool_id!r} carry different cameras, so they cannot "
                "be compared for diversity: register the pool again",
                field="pool_id",
            ) from None
        demos = demo_embeddings(req, strategy, task_rows)
        try:
            sel = select(
                candidate_scores,
                req.n,
                tau=req.tau,
                seed=req.seed,
                strategy=strategy,
                exclude=exclude,
                embeddings=embedded,
                shift_for_gu=estimator == "gu",
                demo_embeddings=demos,
            )
        except ValueError as exc:
            # AMF past its prefill without embeddings says so in the field it needs
            named = str(exc).startswith("demo_embeddings")
            raise InvalidArgument(str(exc), field="demo_embeddings" if named else "body") from exc
        instructions = pool.task_instructions
        queries = []
        for task, idx in sel.picks:
            c = task_rows[task][idx]
            instruction = (
                instructions.get(task) or pb.Observation.FromString(c.observation).instruction
            )
            queries.append(
                QueryRow(
                    query_id=uuid.uuid4().hex,
                    batch_id="",
                    pool_id=req.pool_id,
                    task_id=task,
                    candidate_id=c.candidate_id,
                    init_state_id=c.init_state_id,
                    score=float(scores[c.candidate_id]),
                    status="pending",
                    instruction=instruction,
                    episode_ref="",
                )
            )
        batch_id = uuid.uuid4().hex if req.commit else ""
        if req.commit:
            self.ctx.store.add_query_batch(
                batch_id,
                req.pool_id,
                version,
                strategy,
                estimator,
                req.tau,
                req.seed,
                queries,
                utc_now(),
            )
        return sel, queries, batch_id, features

    @rpc("SelectQueries")
    async def select_queries(
        self, req: pb.SelectQueriesRequest, timeout_s: float | None = None
    ) -> pb.SelectQueriesResponse:
        pool, strategy, estimator, candidates, excluded = await blocking(self._check, req)
        by_estimator, cached, version = await self.pools.pool_scores(
            req.pool_id, req.options, candidates, [estimator], timeout_s
        )
        scores = by_estimator[estimator]
        sel, queries, batch_id, features = await blocking(
            self._select, req, pool, strategy, estimator, candidates, excluded, scores, version
        )
        if req.commit:  # the bus lives on the event loop
            self.ctx.bus.publish(
                pb.ScoreEvent(kind="queries", ensemble_version=version, created_at=utc_now())
            )
        return pb.SelectQueriesResponse(
            batch_id=batch_id,
            queries=[query_pb(q) for q in queries],
            task_scores=sel.task_scores,
            task_weights=sel.task_weights,
            ensemble_version=version,
            scores_cached=cached,
            diversity_features=features,
        )

    def _list(self, req: pb.ListQueriesRequest) -> pb.ListQueriesResponse:
        store = self.ctx.store
        if req.status and req.status not in ("pending", "recorded"):
            raise InvalidArgument(
                f"must be pending or recorded, got {req.status!r}", field="status"
            )
        if req.pool_id and store.get_pool(req.pool_id) is None:
            raise NotFound(f"no pool {req.pool_id!r}", field="pool_id")
        return pb.ListQueriesResponse(
            queries=[query_pb(q) for q in store.list_queries(req.status, req.pool_id)]
        )

    def _mark(self, req: pb.MarkQueryRecordedRequest) -> pb.Query:
        store = self.ctx.store
        if store.get_query(req.query_id) is None:
            raise NotFound(f"no query {req.query_id!r}", field="query_id")
        store.mark_recorded(req.query_id, req.episode_ref, utc_now())
        return query_pb(store.get_query(req.query_id))

    @rpc("ListQueries")
    async def list_queries(self, req: pb.ListQueriesRequest) -> pb.ListQueriesResponse:
        return await blocking(self._list, req)

    @rpc("MarkQueryRecorded")
    async def mark_recorded(self, req: pb.MarkQueryRecordedRequest) -> pb.Query:
        return await blocking(self._mark, req)


def query_pb(q: QueryRow) -> pb.Query:
    return row_message(pb.Query, q)
