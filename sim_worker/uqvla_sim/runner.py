"""Episode runner: one SimEnv episode against the inference service, exactly as a robot would.

Policy rollouts (modes "evaluate" and "calibrate"): at each *decision* the cameras are rendered
and the observation (with task_id / episode_id / step) is sent to ``act``; the first
``execute_steps`` actions of the returned chunk are executed without rendering (rendering is
the dominant cost, physics is ~6 ms/step), then the runner re-plans. The chunking is the SDK's
``ChunkBroker`` over the service as a ``ServicePolicy`` (decision k: seed ``config.seed + k``);
the runner renders only when the broker will re-plan. Retries are the client's only. The episode stops on
success or at the maximum length and is closed on the service with its outcome, so the
service's episode store has the per-decision scores for failure-detection thresholds
("calibrate" rollouts are evaluate rollouts whose successes feed ``calibrate``).

Demonstrations (mode "collect"): the scripted expert acts from privileged state; every control
step is rendered and recorded into a :class:`~uqvla_sim.dataset.Demonstration`.
"""

from __future__ import annotations

import re
import time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from uqvla_client.broker import ChunkBroker, ServicePolicy
from uqvla_client.results import Alarm
from uqvla_client.retry import RetryPolicy
from uqvla_client.types import Observation
from uqvla_sim.dataset import Demonstration
from uqvla_sim.env_api import SimEnv

MODES = ("evaluate", "calibrate", "collect")


class ServiceUnavailable(RuntimeError):
    """The service stayed unreachable through every retry of the client."""


# The worker's client retries (uqvla_client.retry): one layer, so a seeded act is sent at most
# max_attempts times. Longer than the SDK's default so a service restarting between rounds is
# waited for (0.2 s doubling to 3 s, jittered).
RUNNER_RETRY = RetryPolicy(max_attempts=5, initial_backoff=0.2, max_backoff=3.0, jitter=0.5)
CALL_TIMEOUT_S = 60.0  # one call's deadline, its retries included (uqvla_client semantics)


@dataclass(frozen=True)
class RunnerConfig:
    execute_steps: int = 10  # n: actions executed from each chunk before re-planning; 0 = all
    max_steps: int | None = None  # control steps; None = the task's max_steps
    seed: int = 0  # decision k samples with seed + k (reproducible rollouts)
    estimators: tuple[str, ...] = ()  # extra estimators besides "vfd"
    num_samples: int | None = None
    num_steps: int | None = None
    instruction: str | None = None  # e.g. a paraphrase; None = the env's instruction
    render_every_step: bool = False  # only for the benchmark's baseline: render at every step
    # False: observations carry state + object features + language only, never camera images
    # (for low-dim policies, whose demos and rollouts then skip the renderer entirely).
    render: bool = True
    act_timeout_s: float | None = None  # None: call_timeout_s
    # How the worker's client retries and how long one call may take, retries included; the
    # client is connected with them (uqvla_sim.jobs.WorkerContext.client).
    retry: RetryPolicy = RUNNER_RETRY
    call_timeout_s: float | None = CALL_TIMEOUT_S

    def __post_init__(self) -> None:
        if self.execute_steps < 0:
            raise ValueError("execute_steps: must be >= 0 (0 executes the whole chunk)")
        if self.max_steps is not None and self.max_steps < 1:
            raise ValueError("max_steps: must be >= 1")


@dataclass
class DecisionRecord:
    index: int  # decision number within the episode
    step: int  # control step at which the observation was taken
    vfd: float
    scores: dict[str, float]
    alarm: dict[str, Any]  # triggered, threshold, windowed_score, calibrated
    actions: np.ndarray  # float32 (k, D): the actions actually executed from this chunk
    chunk_len: int
    timings: dict[str, float]  # service queue/compute/total ms + round_trip/render ms


@dataclass
class EpisodeRecord:
    episode_id: str
    task_id: str
    init_state_id: int
    mode: str
    success: bool = False
    steps: int = 0
    decisions: list[DecisionRecord] = field(default_factory=list)
    ensemble_version: str = ""
    wall_s: float = 0.0
    render_s: float = 0.0
    physics_s: float = 0.0
    service_s: float = 0.0
    env_build_s: float = 0.0  # building its env before the episode (0.0: the worker's cache had it)
    closed_on_service: bool = False
    expert_seed: int | None = None

    @property
    def vfd(self) -> np.ndarray:
        return np.array([d.vfd for d in self.decisions], dtype=np.float64)

    @property
    def first_alarm_step(self) -> int | None:
        return next((d.step for d in self.decisions if d.alarm.get("triggered")), None)

    def summary(self) -> dict[str, Any]:
        """JSON-friendly summary (no arrays)."""
        v = self.vfd
        return {
            "episode_id": self.episode_id,
            "task_id": self.task_id,
            "init_state_id": self.init_state_id,
            "mode": self.mode,
            "success": self.success,
            "steps": self.steps,
            "num_decisions": len(self.decisions),
            "mean_vfd": float(v.mean()) if v.size else None,
            "max_vfd": float(v.max()) if v.size else None,
            "first_alarm_step": self.first_alarm_step,
            "ensemble_version": self.ensemble_version,
            "wall_s": self.wall_s,
            "render_s": self.render_s,
            "physics_s": self.physics_s,
            "service_s": self.service_s,
            "env_build_s": self.env_build_s,
            "expert_seed": self.expert_seed,
        }

    def to_dict(self) -> dict[str, Any]:
        out = self.summary()
        out["decisions"] = [
            {**asdict(d), "actions": np.asarray(d.actions).tolist()} for d in self.decisions
        ]
        return out


def call_service(fn: Callable[[], Any], what: str, retry: RetryPolicy, *, where: str = "") -> Any:
    """Run one service call (the client retries it under ``retry``, the policy it was connected
    with); a call that stayed unavailable raises ServiceUnavailable naming the address."""
    start = time.monotonic()
    try:
        return fn()
    except Exception as exc:  # noqa: BLE001 - classified just below
        if not _is_unavailable(exc):
            raise
        attempts = getattr(exc, "attempts", 1)
        raise ServiceUnavailable(
            f"{what}: service {where or '(unknown address)'} unavailable after {attempts} "
            f"attempts (of {retry.max_attempts}) over {time.monotonic() - start:.1f} s; "
            f"last error: {exc}"
        ) from exc


def _is_unavailable(exc: BaseException) -> bool:
    code = getattr(exc, "code", None)
    if isinstance(code, str):  # uqvla_client.ServiceError
        return code == "UNAVAILABLE"
    return isinstance(exc, ConnectionError)


def safe_id(text: str) -> str:
    """An id that survives every transport unescaped (URL path segments, gRPC, SQL)."""
    return re.sub(r"[^A-Za-z0-9._~-]+", "-", text).strip("-") or uuid.uuid4().hex


def new_episode_id(task_id: str, init_state_id: int) -> str:
    return safe_id(f"{task_id}-{init_state_id}-{uuid.uuid4().hex[:12]}")


def run_policy_episode(
    env: SimEnv,
    client: Any,
    *,
    init_state_id: int,
    config: RunnerConfig = RunnerConfig(),
    mode: str = "evaluate",
    episode_id: str | None = None,
    service_address: str = "",
    on_decision: Callable[[DecisionRecord], None] | None = None,
) -> EpisodeRecord:
    """Roll out the service's policy for one episode; close it on the service with its outcome."""
    episode = PolicyEpisode(env, init_state_id, config, mode, episode_id, service_address)
    while not episode.done:
        obs = episode.observe()
        t1 = time.perf_counter()
        result = episode.act(client, obs)
        episode.apply(obs, result, time.perf_counter() - t1, on_decision)
    return episode.close(client)


class PolicyEpisode:
    """One policy rollout as a state machine: observe -> act -> apply until done -> close.

    ``run_policy_episode`` drives one of them; ``run_policy_episodes`` drives K in lockstep
    with the K act calls in flight together. Decision k of an episode always uses seed
    ``config.seed + k`` and its own episode id, so an episode's numbers do not depend on which
    other episodes shared the service's batch.
    """

    def __init__(
        self,
        env: SimEnv,
        init_state_id: int,
        config: RunnerConfig,
        mode: str = "evaluate",
        episode_id: str | None = None,
        service_address: str = "",
    ) -> None:
        if mode not in ("evaluate", "calibrate"):
            raise ValueError(f"mode: {mode!r} is not a policy rollout mode (evaluate, calibrate)")
        task = env.task
        self.env, self.config, self.service_address = env, config, service_address
        self.max_steps = config.max_steps or task.max_steps
        self.record = EpisodeRecord(
            episode_id=safe_id(episode_id)
            if episode_id
            else new_episode_id(task.task_id, init_state_id),
            task_id=task.task_id,
            init_state_id=int(init_state_id),
            mode=mode,
        )
        self._t_episode = time.perf_counter()
        env.reset(init_state_id)
        self.step = 0
        self.success = False
        self._render_s = 0.0
        self._broker: ChunkBroker | None = None  # made on the first act, with its client

    @property
    def done(self) -> bool:
        return self.step >= self.max_steps or self.success

    def observe(self) -> Observation:
        t0 = time.perf_counter()
        obs = _observation(
            self.env, self.record, self.step, self.config.instruction, self.config.render
        )
        self._render_s = time.perf_counter() - t0
        return obs

    def act(self, client: Any, obs: Observation) -> dict:
        """Plan decision k (seed ``config.seed + k``): the broker's first action of the chunk."""
        broker = self._broker_for(client)
        if not broker.needs_plan:
            raise RuntimeError("act: the current chunk is not executed yet (call apply first)")
        return call_service(
            lambda: broker.infer(obs),
            f"act (episode {self.record.episode_id}, step {self.step})",
            self.config.retry,
            where=self.service_address,
        )

    def _broker_for(self, client: Any) -> ChunkBroker:
        """One broker per episode over the service policy (plan k: seed + k)."""
        if self._broker is None:
            config = self.config
            policy = ServicePolicy(
                client,
                seed=config.seed,
                estimators=config.estimators,
                num_samples=config.num_samples,
                num_steps=config.num_steps,
                timeout=config.act_timeout_s,
            )
            # execute_steps 0: the whole chunk (a broker's limit is min(this, chunk length))
            self._broker = ChunkBroker(policy, config.execute_steps or 2**31)
        return self._broker

    def apply(
        self,
        obs: Observation,
        first: dict,
        service_s: float,
        on_decision: Callable[[DecisionRecord], None] | None = None,
    ) -> None:
        """Execute the chunk's actions through the broker until it would re-plan (the first
        ``execute_steps``), success, or the episode's last step."""
        config, record, env, broker = self.config, self.record, self.env, self._broker
        result = broker.last_result
        record.render_s += self._render_s
        record.service_s += service_s
        record.ensemble_version = result.ensemble_version
        executed: list[np.ndarray] = []
        action = np.asarray(first["actions"], dtype=np.float32)
        while True:
            if config.render_every_step and executed:
                tr = time.perf_counter()
                env.observe(render=True)  # baseline cost only; the frame is not used
                record.render_s += time.perf_counter() - tr
            tp = time.perf_counter()
            outcome = env.step(action)
            record.physics_s += time.perf_counter() - tp
            executed.append(action)
            self.step += 1
            if outcome.success:
                self.success = True
            if self.success or self.step >= self.max_steps or broker.needs_plan:
                break
            action = np.asarray(broker.infer(None)["actions"], dtype=np.float32)
        decision = DecisionRecord(
            index=len(record.decisions),
            step=obs.step,
            vfd=float(result.vfd),
            scores=dict(result.scores),
            alarm=_alarm_dict(result.alarm),
            actions=np.asarray(executed, dtype=np.float32).reshape(len(executed), -1),
            chunk_len=len(result.actions),
            timings={
                **{k: float(v) for k, v in result.timings.items()},
                "round_trip_ms": service_s * 1e3,
                "render_ms": self._render_s * 1e3,
            },
        )
        record.decisions.append(decision)
        if on_decision is not None:
            on_decision(decision)

    def close(self, client: Any) -> EpisodeRecord:
        record = self.record
        record.success = self.success
        record.steps = self.step
        call_service(
            lambda: client.close_episode(record.episode_id, self.success, task_id=record.task_id),
            f"close_episode {record.episode_id}",
            self.config.retry,
            where=self.service_address,
        )
        record.closed_on_service = True
        record.wall_s = time.perf_counter() - self._t_episode
        return record


def run_policy_episodes(
    starts: Sequence[Callable[[int], PolicyEpisode]],
    client: Any,
    slots: int,
    on_decision: Callable[[int, DecisionRecord], None] | None = None,
    on_done: Callable[[int, EpisodeRecord | BaseException], None] | None = None,
    more: Callable[[int], Sequence[Callable[[int], PolicyEpisode]]] | None = None,
) -> list[EpisodeRecord | BaseException]:
    """Run several episodes, ``slots`` at a time in lockstep; results in the order of ``starts``.

    starts[i](slot) resets slot ``slot``'s environment and returns episode i (each slot needs
    its own env).
    At every step the active slots observe, then their act calls go out together (one thread
    per slot, so the service's engine scores them in one pass), then each slot executes its
    chunk. A slot whose episode ended closes it and takes the next episode from the queue; a
    slot's failure (e.g. the service stayed unavailable) ends only that episode, as the
    exception in its place. More slots than episodes simply leaves slots unused.

    ``more(n)``: asked for up to ``n`` further episodes whenever slots are free and ``starts``
    is used up (the local executor's shared queue, so a worker whose episodes ended early takes
    work another worker would have run after its own); its episodes are appended to the
    results. An empty answer ends the asking.
    """
    from concurrent.futures import ThreadPoolExecutor

    if slots < 1:
        raise ValueError(f"slots: must be >= 1, got {slots}")
    starts = list(starts)
    results: list[EpisodeRecord | BaseException | None] = [None] * len(starts)
    queue = list(range(len(starts)))[::-1]
    free = list(range(slots))[::-1]  # slot numbers, the lowest taken first
    active: dict[int, PolicyEpisode] = {}
    slot_of: dict[int, int] = {}
    asking = more is not None

    def finish(i: int, outcome: EpisodeRecord | BaseException) -> None:
        results[i] = outcome
        active.pop(i, None)
        free.append(slot_of.pop(i))
        free.sort(reverse=True)
        if on_done is not None:
            on_done(i, outcome)

    def take_more() -> None:
        nonlocal asking
        new = list(more(len(free)))  # type: ignore[misc]  # only called while asking
        asking = bool(new)
        queue[:0] = list(range(len(starts), len(starts) + len(new)))[::-1]
        starts.extend(new)
        results.extend([None] * len(new))

    threads = slots if asking else min(slots, max(1, len(starts)))
    with ThreadPoolExecutor(max_workers=threads) as pool:
        while queue or active or asking:
            if asking and free and not queue:
                take_more()
            while queue and free:
                i = queue.pop()
                slot_of[i] = free.pop()
                try:
                    active[i] = starts[i](slot_of[i])
                except Exception as exc:  # noqa: BLE001 - this episode fails, the rest run
                    finish(i, exc)
            if not active:
                continue
            order = sorted(active)
            observed = {}
            for i in order:
                try:
                    observed[i] = active[i].observe()
                except Exception as exc:  # noqa: BLE001
                    finish(i, exc)
            t1 = time.perf_counter()
            futures = {i: pool.submit(active[i].act, client, obs) for i, obs in observed.items()}
            answers = {}
            for i, fut in futures.items():
                try:
                    answers[i] = fut.result()
                except Exception as exc:  # noqa: BLE001
                    finish(i, exc)
            service_s = time.perf_counter() - t1
            for i, result in answers.items():
                episode = active[i]
                try:
                    hook = None if on_decision is None else (lambda d, i=i: on_decision(i, d))
                    episode.apply(observed[i], result, service_s, hook)
                    if episode.done:
                        finish(i, episode.close(client))
                except Exception as exc:  # noqa: BLE001
                    finish(i, exc)
    return results  # type: ignore[return-value]


def collect_demonstration(
    env: SimEnv,
    *,
    init_state_id: int,
    expert_seed: int,
    max_steps: int | None = None,
    instruction: str | None = None,
    query_id: str = "",
    query_index: int = -1,
    demo_id: str = "",
    on_step: Callable[[int], None] | None = None,
    render: bool = True,
) -> tuple[Demonstration, EpisodeRecord]:
    """Let the scripted expert act for one episode, recording every (observation, action)."""
    task = env.task
    max_steps = max_steps or task.max_steps
    record = EpisodeRecord(
        episode_id=new_episode_id(task.task_id, init_state_id),
        task_id=task.task_id,
        init_state_id=int(init_state_id),
        mode="collect",
        expert_seed=int(expert_seed),
    )
    t_episode = time.perf_counter()
    env.reset(init_state_id, expert_seed=expert_seed)
    first = None
    demo: Demonstration | None = None
    success = False
    step = 0
    while step < max_steps and not success:
        t0 = time.perf_counter()
        obs = env.observe(render=render)
        t1 = time.perf_counter()
        action = np.asarray(env.expert_action(), dtype=np.float32)
        if first is None:
            first = obs
            demo = Demonstration(
                task=instruction or obs.instruction or task.instruction,
                task_id=task.task_id,
                init_state_id=int(init_state_id),
                query_id=query_id,
                query_index=int(query_index),
                demo_id=demo_id,
            )
        demo.add(obs, action)
        outcome = env.step(action)
        t2 = time.perf_counter()
        record.render_s += t1 - t0
        record.physics_s += t2 - t1
        step += 1
        success = bool(outcome.success)
        if on_step is not None:
            on_step(step)
    assert demo is not None  # max_steps >= 1
    demo.success = success
    record.success = success
    record.steps = step
    record.wall_s = time.perf_counter() - t_episode
    return demo, record


def _observation(
    env: SimEnv, record: EpisodeRecord, step: int, instruction: str | None, render: bool = True
):
    obs: Observation = env.observe(render=render)
    obs.task_id = record.task_id
    obs.episode_id = record.episode_id
    obs.step = step
    if instruction is not None:
        obs.instruction = instruction
    elif not obs.instruction:
        obs.instruction = env.task.instruction
    return obs


def _alarm_dict(alarm: Any) -> dict[str, Any]:
    """The client's Alarm as a JSON-ready dict (its fields, one definition); None: no alarm."""
    if isinstance(alarm, dict):
        return dict(alarm)
    return asdict(Alarm() if alarm is None else alarm)
