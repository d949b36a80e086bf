"""Episodes, thresholds and calibration: GetEpisode, ListEpisodes, CloseEpisode,
CalibrateThresholds, SetThreshold, ListThresholds.

Every method is SQLite (and calibration numpy) work, so it runs on a worker thread; only the
event publication stays on the event loop, where the bus lives.
"""

from __future__ import annotations

import math

import numpy as np

from uqvla.server import episode_keys
from uqvla.server.errors import FailedPrecondition, InvalidArgument, NotFound
from uqvla.server.models import utc_now
from uqvla.server.scoring import ESTIMATORS
from uqvla.server.service_context import ServiceContext, blocking, rpc
from uqvla.server.store import ThresholdRow, row_message
from uqvla_client.v1 import uncertainty_pb2 as pb


class EpisodeService:
    def __init__(self, ctx: ServiceContext) -> None:
        self.ctx = ctx

    # ---- episodes --------------------------------------------------------------------

    def _episode(self, episode_id: str, include_decisions: bool = True) -> pb.Episode:
        store = self.ctx.store
        row = store.get_episode(episode_id)
        if row is None:
            raise NotFound(f"no episode {episode_id!r}", field="episode_id")
        decisions = store.decisions(row.episode_id) if include_decisions else []
        return row_message(
            pb.Episode, row, decisions=[row_message(pb.Decision, d) for d in decisions]
        )

    def _list(self, req: pb.ListEpisodesRequest) -> pb.ListEpisodesResponse:
        if req.status and req.status not in ("open", "closed"):
            raise InvalidArgument(f"must be open or closed, got {req.status!r}", field="status")
        rows = self.ctx.store.list_episodes(req.task_id, req.status)
        return pb.ListEpisodesResponse(
            episodes=[self._episode(r.episode_id, req.include_decisions) for r in rows]
        )

    def _close(self, req: pb.CloseEpisodeRequest, operator: bool, now: str) -> pb.Episode:
        store = self.ctx.store
        row = store.get_episode(req.episode_id)
        if row is None:
            raise NotFound(f"no episode {req.episode_id!r}", field="episode_id")
        if row.status == "closed":
            raise FailedPrecondition(
                f"episode {req.episode_id!r} is already closed", field="episode_id"
            )
        with episode_keys.store_errors(req.episode_id, req.episode_key, "episode_id"):
            store.close_open_episode(
                req.episode_id,
                req.success,
                req.task_id,
                now,
                presented_hash=episode_keys.presented(req.episode_key, operator),
            )
        return self._episode(req.episode_id)

    @rpc("GetEpisode")
    async def get_episode(self, req: pb.EpisodeRequest) -> pb.Episode:
        return await blocking(self._episode, req.episode_id)

    @rpc("ListEpisodes")
    async def list_episodes(self, req: pb.ListEpisodesRequest) -> pb.ListEpisodesResponse:
        return await blocking(self._list, req)

    @rpc("CloseEpisode")
    async def close_episode(
        self, req: pb.CloseEpisodeRequest, operator: bool = False
    ) -> pb.Episode:
        """Needs the episode's write key or the operator token (episode_keys)."""
        now = utc_now()
        ep = await blocking(self._close, req, operator, now)
        self.ctx.bus.publish(
            pb.ScoreEvent(
                kind="episode_closed",
                episode_id=ep.episode_id,
                task_id=ep.task_id,
                created_at=now,
                ensemble_version=ep.ensemble_version,
            )
        )
        return ep

    # ---- thresholds ------------------------------------------------------------------

    def _calibrate(self, req: pb.CalibrateRequest) -> pb.ThresholdsResponse:
        from uqvla.metrics import calibrate_threshold

        store = self.ctx.store
        quantile = req.quantile or 0.95
        if not 0.0 < quantile <= 1.0:
            raise InvalidArgument(f"must be in (0, 1], got {quantile}", field="quantile")
        window, estimator = _window_and_estimator(req)
        episodes = [e for e in store.list_episodes(req.task_id, "closed") if e.success]
        per_task: dict[str, list[np.ndarray]] = {}
        for e in episodes:
            scores = [
                d.scores[estimator] for d in store.decisions(e.episode_id) if estimator in d.scores
            ]
            if scores:
                per_task.setdefault(e.task_id, []).append(np.asarray(scores, dtype=np.float64))
        if not per_task:
            what = f"task {req.task_id!r}" if req.task_id else "any task"
            raise NotFound(
                f"no successful closed episodes with {estimator} scores for {what}", field="task_id"
            )
        out = []
        now = utc_now()
        for task, runs in sorted(per_task.items()):
            value = float(calibrate_threshold(runs, quantile, window))
            row = ThresholdRow(task, value, window, estimator, len(runs), quantile)
            store.put_threshold(row, now)
            out.append(threshold_pb(row))
        return pb.ThresholdsResponse(thresholds=out)

    def _set_threshold(self, req: pb.SetThresholdRequest) -> pb.Threshold:
        if not req.task_id:
            raise InvalidArgument("required", field="task_id")
        if not math.isfinite(req.threshold):
            raise InvalidArgument("must be finite", field="threshold")
        window, estimator = _window_and_estimator(req)
        row = ThresholdRow(req.task_id, float(req.threshold), window, estimator, 0, 0.0)
        self.ctx.store.put_threshold(row, utc_now())
        return threshold_pb(row)

    def _list_thresholds(self, req: pb.ListThresholdsRequest) -> pb.ThresholdsResponse:
        rows = self.ctx.store.list_thresholds(req.task_id)
        return pb.ThresholdsResponse(thresholds=[threshold_pb(r) for r in rows])

    @rpc("CalibrateThresholds")
    async def calibrate(self, req: pb.CalibrateRequest) -> pb.ThresholdsResponse:
        return await blocking(self._calibrate, req)

    @rpc("SetThreshold")
    async def set_threshold(self, req: pb.SetThresholdRequest) -> pb.Threshold:
        return await blocking(self._set_threshold, req)

    @rpc("ListThresholds")
    async def list_thresholds(self, req: pb.ListThresholdsRequest) -> pb.ThresholdsResponse:
        return await blocking(self._list_thresholds, req)


def threshold_pb(r: ThresholdRow) -> pb.Threshold:
    return row_message(pb.Threshold, r)


def _window_and_estimator(req: pb.CalibrateRequest | pb.SetThresholdRequest) -> tuple[int, str]:
    """A threshold's window (default 1) and estimator (default vfd), checked."""
    window = req.window or 1
    if window < 1:
        raise InvalidArgument(f"must be >= 1, got {window}", field="window")
    estimator = req.estimator or "vfd"
    if estimator not in ESTIMATORS:
        raise InvalidArgument(f"unknown estimator {estimator!r}", field="estimator")
    return window, estimator
