"""Inference: Act (one chunk + scores + the episode's alarm) and ScoreVFD (a batch of scores).

Options are parsed in ``request_options``; model work goes through the engine. The episode
lookups and the decision log are SQLite, so they run on a worker thread (``blocking``).
"""

from __future__ import annotations

import numpy as np

from uqvla.server import episode_keys, limits, output_checks
from uqvla.server.episode_stac import decision_stac
from uqvla.server.errors import FailedPrecondition, InvalidArgument
from uqvla.server.models import utc_now
from uqvla.server.request_options import (
    SEED_MOD,
    deadline,
    observations,
    request_seed,
    sampling_options,
    timings,
)
from uqvla.server.service_context import ServiceContext, blocking, rpc
from uqvla.server.store import EpisodeRow, ThresholdRow
from uqvla_client.v1 import uncertainty_pb2 as pb


class InferenceService:
    def __init__(self, ctx: ServiceContext) -> None:
        self.ctx = ctx

    def _episode_state(
        self, obs_msg: pb.Observation, key: str, operator: bool
    ) -> tuple[EpisodeRow | None, ThresholdRow | None]:
        """The episode's row and its task's threshold, after the write-key check."""
        store = self.ctx.store
        episode = store.get_episode(obs_msg.episode_id)
        if episode is not None and episode.status == "closed":
            raise FailedPrecondition(
                f"episode {obs_msg.episode_id!r} is closed", field="observation.episode_id"
            )
        episode_keys.check_before_compute(
            store.episode_key_hash(obs_msg.episode_id) if episode else None,
            obs_msg.episode_id,
            key,
            operator,
        )
        task_id = obs_msg.task_id or (episode.task_id if episode else "")
        return episode, (store.get_threshold(task_id) if task_id else None)

    @rpc("Act")
    async def act(
        self, req: pb.ActRequest, timeout_s: float | None = None, operator: bool = False
    ) -> pb.ActResponse:
        """``operator``: the caller presented the configured bearer token (episode_keys)."""
        ctx = self.ctx
        if not req.HasField("observation"):
            raise InvalidArgument("missing", field="observation")
        obs_msg = req.observation
        [obs] = observations(ctx, [obs_msg], "observation")
        episode = None
        threshold = None
        if obs_msg.episode_id:
            episode, threshold = await blocking(
                self._episode_state, obs_msg, req.episode_key, operator
            )
        extra = [threshold.estimator] if threshold else []
        options = sampling_options(
            ctx, req.options, extra, "threshold.estimator", episode=bool(obs_msg.episode_id)
        )
        seed = request_seed(req.options)
        result = await ctx.engine.submit([obs], [seed], options, deadline(ctx, timeout_s))
        scores = result.scores[0]
        output_checks.check_act(result.actions[0], scores, result.version)
        ctx.metrics.observe_scores(result.scores)
        alarm = pb.Alarm(calibrated=False)
        new_key = ""
        if obs_msg.episode_id:
            wants_stac = "stac" in options.estimators and result.samples is not None
            samples = result.samples[0] if wants_stac else None
            alarm, new_key, scores = await self._record_decision(
                obs_msg,
                episode,
                threshold,
                scores,
                result.version,
                req.episode_key,
                operator,
                samples,
            )
        return pb.ActResponse(
            episode_key=new_key,
            actions=_tensor(result.actions[0]),
            vfd=scores["vfd"],
            scores=scores,
            alarm=alarm,
            timings=timings(result),
            ensemble_version=result.version,
            seed=seed,
        )

    def _log_decision(
        self,
        obs_msg,
        task_id,
        threshold,
        scores,
        version,
        key: str,
        operator: bool,
        now: str,
        samples=None,
    ) -> tuple[pb.Alarm, str, dict[str, float]]:
        """Per-decision score + docs/method.md §6 alarm: windowed score vs the task's threshold.

        samples: this decision's chunks when STAC was asked for; STAC against the episode's
        previous decision joins ``scores`` when there is one (``episode_stac``).
        Returns the alarm, the new write key when this decision opened the episode, and the
        scores as logged."""
        store = self.ctx.store
        if samples is not None:
            value = decision_stac(
                store.last_samples(obs_msg.episode_id), int(obs_msg.step), samples
            )
            scores = scores if value is None else {**scores, "stac": value}
        alarm = pb.Alarm(calibrated=False)
        if threshold is not None and threshold.estimator not in scores:
            # no score at this decision (STAC's first one): nothing to compare, no alarm
            alarm = pb.Alarm(triggered=False, threshold=threshold.threshold, calibrated=True)
        elif threshold is not None:
            from uqvla.metrics import windowed_scores

            # the window ending at this decision needs only the previous window - 1 scores
            history = (
                store.recent_scores(obs_msg.episode_id, threshold.estimator, threshold.window - 1)
                if threshold.window > 1
                else []
            )
            history.append(scores[threshold.estimator])
            windowed = float(
                windowed_scores(np.asarray(history, dtype=np.float64), threshold.window)[-1]
            )
            alarm = pb.Alarm(
                triggered=windowed > threshold.threshold,
                threshold=threshold.threshold,
                windowed_score=windowed,
                calibrated=True,
            )
        new_key = episode_keys.new_key()
        with episode_keys.store_errors(obs_msg.episode_id, key, "observation.episode_id"):
            opened = store.append_decision(
                obs_msg.episode_id,
                task_id,
                version,
                int(obs_msg.step),
                scores,
                alarm.triggered,
                now,
                new_key_hash=episode_keys.key_hash(new_key),
                presented_hash=episode_keys.presented(key, operator),
                samples=samples,
            )
        return alarm, (new_key if opened else ""), scores

    async def _record_decision(
        self, obs_msg, episode, threshold, scores, version, key: str, operator: bool, samples
    ) -> tuple[pb.Alarm, str, dict[str, float]]:
        ctx = self.ctx
        task_id = obs_msg.task_id or (episode.task_id if episode else "")
        now = utc_now()
        alarm, new_key, scores = await blocking(
            self._log_decision,
            obs_msg,
            task_id,
            threshold,
            scores,
            version,
            key,
            operator,
            now,
            samples,
        )
        if alarm.triggered:  # counted once the decision is recorded
            ctx.metrics.alarms.inc()
        ctx.bus.publish(  # the bus lives on the event loop
            pb.ScoreEvent(
                kind="decision",
                episode_id=obs_msg.episode_id,
                task_id=task_id,
                step=int(obs_msg.step),
                vfd=scores["vfd"],
                scores=scores,
                alarm=alarm.triggered,
                ensemble_version=version,
                created_at=now,
            )
        )
        return alarm, new_key, scores

    @rpc("ScoreVFD")
    async def score(self, req: pb.ScoreRequest, timeout_s: float | None = None) -> pb.ScoreResponse:
        ctx = self.ctx
        n = len(req.observations)
        if n == 0:
            raise InvalidArgument("at least one observation is required", field="observations")
        limits.check_observation_count(n, ctx.settings)
        obs = observations(ctx, req.observations, "observations")
        options = sampling_options(ctx, req.options)
        seed = request_seed(req.options)
        seeds = [(seed + i) % SEED_MOD for i in range(n)]
        result = await ctx.engine.submit(obs, seeds, options, deadline(ctx, timeout_s))
        output_checks.check_rows(result.scores, result.version, "observations")
        ctx.metrics.observe_scores(result.scores)
        return pb.ScoreResponse(
            rows=[pb.ScoreRow(scores=row) for row in result.scores],
            timings=timings(result),
            ensemble_version=result.version,
            seed=seed,
        )


def _tensor(arr: np.ndarray) -> pb.Tensor:
    from uqvla_client.codec import tensor_to_pb

    return tensor_to_pb(np.ascontiguousarray(arr, dtype=np.float32))
