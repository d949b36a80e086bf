"""Candidate pools and their score cache: RegisterPool, GetPool, ListPools, ScorePool.

The one score-cache key lives here: ScorePool and SelectQueries fill the cache through
``pool_scores`` and the dashboard reads it back with the same key. Registration (decoding and bounding every
candidate) and all SQLite work run on a worker thread.
"""

from __future__ import annotations

from uqvla.server import output_checks, validation
from uqvla.server.errors import FailedPrecondition, InvalidArgument, NotFound
from uqvla.server.models import utc_now
from uqvla.server.request_options import SEED_MOD, deadline, observation, sampling_options
from uqvla.server.service_context import ServiceContext, blocking, rpc
from uqvla.server.store import CandidateRow
from uqvla_client.v1 import uncertainty_pb2 as pb

POOL_GROUP = "pool"  # the engine's pass group of pool scoring (ScorePool, SelectQueries)


def score_cache_key(num_samples: int, num_steps: int, noise_mode: str, seed_base: int) -> str:
    """Everything besides ensemble version and estimator that changes a cached pool score."""
    return f"B{num_samples}-N{num_steps}-{noise_mode}-seed{seed_base}"


class PoolService:
    def __init__(self, ctx: ServiceContext) -> None:
        self.ctx = ctx

    def _register(self, req: pb.RegisterPoolRequest) -> pb.PoolInfo:
        ctx = self.ctx
        if not req.pool_id:
            raise InvalidArgument("required", field="pool_id")
        if not req.candidates:
            raise InvalidArgument("at least one candidate is required", field="candidates")
        if len(req.candidates) > ctx.settings.max_pool_candidates:
            raise InvalidArgument(
                f"{len(req.candidates)} candidates exceed the limit of {ctx.settings.max_pool_candidates}",
                field="candidates",
            )
        rows, seen, cameras = [], set(), None
        for i, c in enumerate(req.candidates):
            f = f"candidates[{i}]"
            if not c.candidate_id:
                raise InvalidArgument("required", field=f"{f}.candidate_id")
            if c.candidate_id in seen:
                raise InvalidArgument(
                    f"duplicate candidate id {c.candidate_id!r}", field=f"{f}.candidate_id"
                )
            if not c.task_id:
                raise InvalidArgument("required", field=f"{f}.task_id")
            seen.add(c.candidate_id)
            observation(ctx, c.observation, f"{f}.observation", extra_cameras=True)
            layout = validation.all_cameras(c.observation, f"{f}.observation")
            if cameras is None:
                cameras = layout
            validation.same_cameras(layout, cameras, f"{f}.observation")
            rows.append(
                CandidateRow(
                    c.candidate_id, c.task_id, c.init_state_id, c.observation.SerializeToString()
                )
            )
        ctx.store.create_pool(req.pool_id, rows, dict(req.task_instructions), utc_now())
        return self._info(req.pool_id)

    def _info(self, pool_id: str) -> pb.PoolInfo:
        row = self.ctx.store.get_pool(pool_id)
        if row is None:
            raise NotFound(f"no pool {pool_id!r}", field="pool_id")
        return pb.PoolInfo(
            pool_id=row.pool_id,
            num_candidates=row.num_candidates,
            task_ids=row.task_ids,
            created_at=row.created_at,
        )

    def _list(self) -> pb.ListPoolsResponse:
        return pb.ListPoolsResponse(
            pools=[self._info(p.pool_id) for p in self.ctx.store.list_pools()]
        )

    @rpc("RegisterPool")
    async def register_pool(self, req: pb.RegisterPoolRequest) -> pb.PoolInfo:
        return await blocking(self._register, req)

    @rpc("GetPool")
    async def get_pool(self, req: pb.GetPoolRequest) -> pb.PoolInfo:
        return await blocking(self._info, req.pool_id)

    @rpc("ListPools")
    async def list_pools(self, _req: pb.ListPoolsRequest | None = None) -> pb.ListPoolsResponse:
        return await blocking(self._list)

    @rpc("ScorePool")
    async def score_pool(
        self, req: pb.ScorePoolRequest, timeout_s: float | None = None
    ) -> pb.ScorePoolResponse:
        if not req.pool_id:
            raise InvalidArgument("required", field="pool_id")
        await blocking(self._info, req.pool_id)  # NOT_FOUND before any scoring
        candidates = await blocking(self.ctx.store.candidates, req.pool_id)
        estimators = ["vfd", *dict.fromkeys(e for e in req.options.estimators if e != "vfd")]
        scores, cached, version = await self.pool_scores(
            req.pool_id, req.options, candidates, estimators, timeout_s
        )
        return pb.ScorePoolResponse(
            pool_id=req.pool_id,
            ensemble_version=version,
            cached=cached,
            candidates=[
                pb.CandidateScores(
                    candidate_id=c.candidate_id,
                    task_id=c.task_id,
                    scores={e: scores[e][c.candidate_id] for e in estimators},
                )
                for c in candidates
            ],
        )

    async def pool_scores(
        self,
        pool_id: str,
        options_pb: pb.SamplingOptions,
        candidates: list[CandidateRow],
        estimators: list[str],
        timeout_s,
    ) -> tuple[dict[str, dict[str, float]], bool, str]:
        """estimator -> candidate -> score under the current version, from the cache when possible.

        Candidate i of the pool is scored with seed base + i, so a cached score equals a
        fresh one; the cache key includes the version and everything that changes numbers.
        A candidate missing from any requested estimator's cache is scored for all of them.
        """
        ctx = self.ctx
        options = sampling_options(ctx, options_pb, [e for e in estimators if e != "vfd"])
        base = int(options_pb.seed) if (options_pb.has_seed or options_pb.seed) else 0
        version = ctx.models.require().version
        key = score_cache_key(options.num_samples, options.num_steps, options.noise_mode, base)

        def cached() -> dict[str, dict[str, float]]:
            return {e: ctx.store.cached_scores(pool_id, version, key, e) for e in estimators}

        have = await blocking(cached)
        missing = [
            (i, c)
            for i, c in enumerate(candidates)
            if any(c.candidate_id not in have[e] for e in estimators)
        ]
        if not missing:
            return have, True, version
        spec = ctx.models.require().spec
        chunk = ctx.settings.max_batch

        def decode(part):
            return [
                validation.observation(
                    pb.Observation.FromString(c.observation),
                    spec,
                    f"candidates[{i}].observation",
                    extra_cameras=True,
                )
                for i, c in part
            ]

        fresh: dict[str, dict[str, float]] = {}
        for start in range(0, len(missing), chunk):
            part = missing[start : start + chunk]
            obs = await blocking(decode, part)
            seeds = [(base + i) % SEED_MOD for i, _ in part]
            # a pass of its own (group): the chunk's scores do not depend on concurrent act calls
            result = await ctx.engine.submit(
                obs, seeds, options, deadline(ctx, timeout_s), group=POOL_GROUP
            )
            if result.version != version:  # a reload landed mid-scoring: start over on the new one
                return await self.pool_scores(
                    pool_id, options_pb, candidates, estimators, timeout_s
                )
            bad = output_checks.first_bad_row(result.scores)
            if bad is not None:  # never cached, never selected
                i, c = part[bad[0]]
                raise FailedPrecondition(
                    f"candidate {c.candidate_id!r} (candidates[{i}]) of pool {pool_id!r} "
                    f"scores non-finite {bad[1]} under ensemble {version!r}; every candidate is "
                    "scored for the task scores: register the pool again without it",
                    field="pool_id",
                )
            for (_, c), row in zip(part, result.scores, strict=True):
                for est, val in row.items():
                    fresh.setdefault(est, {})[c.candidate_id] = val
        await blocking(ctx.store.put_scores, pool_id, version, key, fresh)
        for e in estimators:
            have[e].update(fresh.get(e, {}))
        return have, False, version
