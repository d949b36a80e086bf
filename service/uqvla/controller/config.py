"""The experiment configuration: one YAML/JSON file, validated once into frozen pydantic models.

Everything a run needs is named here (docs/method.md §4-§6): suite and tasks, acquisition arms
(strategy, estimator, tau), R, n_e, lambda, training sizes, evaluation rollouts, seeds, the
service address ("embedded" starts one in-process) and the executor. Bad input fails here with
pydantic's message naming the field (e.g. ``rounds``, ``arms.1.strategy``).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from uqvla.names import (
    ENSEMBLE_ESTIMATORS,
    EPISODE_ESTIMATORS,
    ESTIMATORS,
    PREFIX_ESTIMATORS,
    Estimator,
    Strategy,
)

# Report order (the paper's ranking), not a second list of names: the same set as ESTIMATORS.
REPORT_ESTIMATORS: tuple[Estimator, ...] = (
    "vfd",
    "gu",
    "action_l2",
    "ace",
    "decu",
    "entropy",
    "perplexity",
    "stac",
    "rnd_oe",
)
assert set(REPORT_ESTIMATORS) == set(ESTIMATORS)
# What the controller's members (uqvla.default: no VLM prefix) can score, in report order.
MEMBER_ESTIMATORS: tuple[Estimator, ...] = tuple(
    e for e in REPORT_ESTIMATORS if e in ENSEMBLE_ESTIMATORS
)
# What a candidate (one observation) can be scored with: calibration and selection. The
# episode estimators (STAC) need consecutive decisions: failure detection only.
POOL_ESTIMATORS: tuple[Estimator, ...] = tuple(
    e for e in MEMBER_ESTIMATORS if e not in EPISODE_ESTIMATORS
)
EXPERIMENTS = ("active", "calibration", "failure", "paraphrase")


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class ArmConfig(_Frozen):
    """One acquisition method compared in the run (e.g. SAVE with VFD at tau = 2.5)."""

    name: str = Field(pattern=r"^[A-Za-z0-9._-]+$")
    strategy: Strategy = "save"
    estimator: Estimator = "vfd"
    tau: float = Field(1.0, ge=0.0)
    members: int | None = Field(
        None, ge=2, le=8, description="ensemble size M (sweep); None = top-level"
    )

    @model_validator(mode="after")
    def _pool_estimator(self) -> ArmConfig:
        if self.estimator in EPISODE_ESTIMATORS:
            raise ValueError(
                f"estimator: {self.estimator!r} scores consecutive decisions of an episode, "
                f"not candidates; selection takes one of {POOL_ESTIMATORS}"
            )
        return self


def _refuse_prefix(where: str, estimators) -> None:
    """Default members have no VLM prefix, so no entropy/perplexity (SmolVLA members have)."""
    for est in estimators:
        if est in PREFIX_ESTIMATORS:
            raise ValueError(
                f"{where}: {est!r} needs members with a VLM prefix (policy.kind: smolvla); "
                "policy.kind 'default' members have none"
            )


class PolicyConfig(_Frozen):
    """What the members are: the default policy (its sizes, uqvla.policies.default.
    DefaultPolicyConfig fields) or SmolVLA fine-tuned from a local LeRobot checkpoint
    (``kind: smolvla``, ``checkpoint``; the sizes below are then the checkpoint's own and
    ignored, uqvla.controller.smolvla_policy)."""

    kind: Literal["default", "smolvla"] = "default"
    checkpoint: str | None = Field(
        None,
        description="smolvla: a local LeRobot SmolVLA checkpoint folder (config.json, "
        "model.safetensors, processors, vlm/); $VARS and ~ are expanded; never downloaded",
    )
    chunk_len: int = Field(16, ge=1)
    cameras: tuple[str, ...] = ()  # () = low-dim policy (state + object features + language)
    image_size: int = Field(64, ge=8)
    use_features: bool = True
    context_dim: int = Field(64, ge=1)
    cnn_channels: tuple[int, ...] = (16, 32, 64)
    hidden_dim: int = Field(128, ge=1)
    num_blocks: int = Field(2, ge=1)

    @field_validator("checkpoint")
    @classmethod
    def _expand(cls, value: str | None) -> str | None:
        # a variable that is not set stays as written: check_policy_checkpoint names it
        return None if value is None else os.path.expanduser(os.path.expandvars(value))

    @model_validator(mode="after")
    def _checkpoint(self) -> PolicyConfig:
        if self.kind == "smolvla" and not self.checkpoint:
            raise ValueError(
                "policy.checkpoint: kind 'smolvla' fine-tunes a local LeRobot SmolVLA "
                "checkpoint; set policy.checkpoint to its folder (nothing is downloaded at "
                "run time)"
            )
        if self.kind == "default" and self.checkpoint is not None:
            raise ValueError(
                "policy.checkpoint: the default policy trains from scratch; a checkpoint "
                "needs policy.kind: smolvla"
            )
        return self

    @property
    def renders(self) -> bool:
        """Whether the members read cameras (the low-dim default policy: never)."""
        return self.kind == "smolvla" or bool(self.cameras)


class TrainingConfig(_Frozen):
    pretrain_steps: int = Field(4000, ge=1)
    finetune_steps: int = Field(4000, ge=1)
    batch_size: int = Field(32, ge=1)
    lr: float = Field(3e-4, gt=0)
    warmup_steps: int = Field(200, ge=0)
    lam: float = Field(0.5, ge=0.0, le=1.0, description="P(sample from D_pre), eq. 14")
    threads: int = Field(1, ge=1)
    fused_optimizer: bool = Field(
        True,
        description="torch's fused AdamW kernel (~1.5x faster steps on the CPU, equal up to "
        "float rounding); false: torch's per-tensor loop, which earlier runs used",
    )
    parallel_members: bool = Field(
        True,
        description="train each member as its own executor job (in parallel); false: one "
        "after another in the controller process",
    )


class EvalConfig(_Frozen):
    rollouts_per_task: int = Field(30, ge=1)
    max_steps: int | None = Field(None, ge=1, description="None = each task's max_steps")
    execute_steps: int = Field(10, ge=0)
    paraphrase: int | None = Field(
        None, ge=0, description="language variation: instruction variant index (0 = canonical)"
    )


class FailureConfig(_Frozen):
    arm: str | None = None  # whose final ensemble is rolled out; None = the first arm
    calibration_successes: int = Field(
        10, ge=1, description="N: successful calibration rollouts per task (the paper's 10)"
    )
    calibration_max_rollouts: int | None = Field(
        None, ge=1, description="calibration tries per task before giving up; None = 4 N"
    )
    test_rollouts_per_task: int = Field(30, ge=1)
    estimators: tuple[str, ...] = MEMBER_ESTIMATORS
    quantiles: tuple[float, ...] = tuple(round(0.90 + 0.01 * i, 2) for i in range(10))
    window: int = Field(1, ge=1)

    @property
    def calibration_budget(self) -> int:
        """Fresh init states per task the calibration may try (bounded collection)."""
        return self.calibration_max_rollouts or 4 * self.calibration_successes

    @model_validator(mode="after")
    def _budget(self) -> FailureConfig:
        if self.calibration_budget < self.calibration_successes:
            raise ValueError(
                f"failure.calibration_max_rollouts: {self.calibration_max_rollouts} tries "
                f"cannot give {self.calibration_successes} successes"
            )
        return self


class ParaphraseConfig(_Frozen):
    """Language variation (the paper's ``language_variation``): the final policy of one arm
    rolled out, and the pool scored, under each instruction variant of every target task."""

    arm: str | None = None  # whose final ensemble; None = the first arm
    variants: tuple[int, ...] = Field(
        (0, 1, 2, 3, 4),
        min_length=2,
        description="indices into each task's instructions (0 = the canonical instruction, "
        "1.. = the suite's paraphrases)",
    )
    rollouts_per_task: int = Field(4, ge=1, description="per variant, from the evaluation states")

    @field_validator("variants")
    @classmethod
    def _variants(cls, value: tuple[int, ...]) -> tuple[int, ...]:
        if value[0] != 0 or len(set(value)) != len(value) or min(value) < 0:
            raise ValueError(
                f"variants: distinct non-negative indices starting with 0 (the canonical "
                f"instruction every paraphrase is compared with), got {list(value)}"
            )
        return value


class ServiceConfig(_Frozen):
    address: str = "embedded"  # or grpc://host:port / http://host:port of a running service
    token: str | None = None
    num_samples: int = Field(5, ge=1, description="embedded: B noise samples")
    num_steps: int = Field(10, ge=1, description="embedded: N_s Euler steps")
    max_batch: int = Field(16, ge=1)
    torch_threads: int | None = Field(
        None,
        ge=1,
        description="embedded: torch's intra-op threads in the controller process, which runs "
        "the service's batches (None: torch's default, one per core). On a CPU shared with sim "
        "workers and member processes, 1 spends less CPU per batch (docs/benchmarks.md)",
    )
    device: str = Field(
        "cpu",
        pattern=r"^(cpu|cuda(:[0-9]+)?)$",
        description="embedded: where the service runs the members (cuda on a GPU host; "
        "falls back to cpu where no GPU is visible)",
    )

    @model_validator(mode="after")
    def _address(self) -> ServiceConfig:
        if self.address != "embedded" and not self.address.startswith(
            ("grpc://", "http://", "https://")
        ):
            raise ValueError(
                f"service.address: expected 'embedded', grpc://host:port or http://host:port, "
                f"got {self.address!r}"
            )
        return self


class ExecutorConfig(_Frozen):
    kind: Literal["local", "ray"] = "local"
    workers: int = Field(2, ge=1)
    camera_size: int = 64
    ray_address: str | None = None
    envs_per_worker: int = Field(
        1,
        ge=1,
        description="K: rollout environments a worker steps in lockstep, their act calls "
        "scored in one engine pass (1 = one episode at a time)",
    )
    demos_per_append: int = Field(
        8,
        ge=1,
        description="most demonstrations a worker simulates and then publishes with one "
        "dataset append (appends are serialised and cost ~1 s each; 1 = one per demo)",
    )
    overlap_arms: bool = Field(
        False,
        description="after pretraining, run the arms of a seed as concurrent chains (one "
        "arm evaluates while another fine-tunes); results equal the serial order's",
    )
    overlap_pool_scores: bool = Field(
        True,
        description="score an evaluated version's pool while its evaluation rollouts run, "
        "not after them; the scores are the same",
    )
    overlap_pool_renders: bool = Field(
        True,
        description="render the candidate pool while Pi_0's members train, not after them "
        "(the renders need no ensemble); the renders are the same",
    )
    training_workers: int | None = Field(
        None, ge=1, description="local: processes for member-training jobs; None = M"
    )
    gpus_per_member: float = Field(
        0.0,
        ge=0.0,
        description="GPUs each member-training job reserves on ray; > 0 trains on cuda (local: "
        "unreserved, the jobs share the visible GPU)",
    )


class ExperimentConfig(_Frozen):
    name: str = Field(pattern=r"^[A-Za-z0-9._-]+$")
    experiments: tuple[Literal["active", "calibration", "failure", "paraphrase"], ...] = ("active",)
    suite: str = "tabletop"
    target_tasks: tuple[str, ...] = Field(min_length=2)
    pretrain_tasks: tuple[str, ...] = ()
    pretrain_demos_per_task: int = Field(10, ge=0)
    pretrain_target_demos_per_task: int = Field(
        1, ge=0, description="'a few' target demos in D_pre"
    )
    pool_size_per_task: int = Field(10, ge=1, description="L candidate initial states per task")
    arms: tuple[ArmConfig, ...] = Field(min_length=1)
    rounds: int = Field(15, ge=1, description="R")
    queries_per_round: int = Field(5, ge=1, description="n_e")
    exclude_previous: bool = False
    members: int = Field(2, ge=2, le=8, description="M")
    seeds: tuple[int, ...] = Field((0,), min_length=1)
    # RND-OE is left out by default: it needs a predictor trained for every round's ensemble
    # (the failure experiment trains one for the ensemble it rolls out)
    calibration_estimators: tuple[str, ...] = tuple(e for e in POOL_ESTIMATORS if e != "rnd_oe")
    # Ensemble-size ablation: every round's pool is also scored (VFD) by the first M members of
    # the trained ensemble, for each M here (stored as "m<M>:vfd"; docs/method.md "Ablations").
    calibration_ensemble_sizes: tuple[int, ...] = ()
    # Laplace row: every round's ensemble's member 0 gets a last-layer Laplace fit on that
    # round's training data, and its K posterior samples score the same pool candidates
    # (stored as "laplace:vfd"; uqvla.controller.laplace_rows). 0: no Laplace row.
    calibration_laplace_samples: int = Field(0, ge=0, le=32, description="K (0: off)")
    policy: PolicyConfig = PolicyConfig()
    training: TrainingConfig = TrainingConfig()
    evaluation: EvalConfig = EvalConfig()
    failure: FailureConfig = FailureConfig()
    paraphrase: ParaphraseConfig | None = None
    service: ServiceConfig = ServiceConfig()
    executor: ExecutorConfig = ExecutorConfig()
    expert_attempts: int = Field(3, ge=1)

    @model_validator(mode="after")
    def _check(self) -> ExperimentConfig:
        names = [a.name for a in self.arms]
        if len(set(names)) != len(names):
            raise ValueError(f"arms: duplicate arm names {names}")
        for est in (*self.calibration_estimators, *self.failure.estimators):
            if est not in ESTIMATORS:
                raise ValueError(f"estimator {est!r} not one of {ESTIMATORS}")
        if self.policy.kind != "smolvla":
            for i, arm in enumerate(self.arms):
                _refuse_prefix(f"arms.{i}.estimator", [arm.estimator])
            _refuse_prefix("calibration_estimators", self.calibration_estimators)
            _refuse_prefix("failure.estimators", self.failure.estimators)
        for est in self.calibration_estimators:
            if est in EPISODE_ESTIMATORS:
                raise ValueError(
                    f"calibration_estimators: {est!r} needs consecutive decisions of an episode "
                    f"(failure.estimators takes it); calibration takes {POOL_ESTIMATORS}"
                )
        if self.failure.arm is not None and self.failure.arm not in names:
            raise ValueError(f"failure.arm: {self.failure.arm!r} is not an arm ({names})")
        if len(set(self.target_tasks)) != len(self.target_tasks):
            raise ValueError("target_tasks: duplicates")
        # exclude_previous never repeats a candidate: the pool must last all R rounds.
        pool = self.pool_size_per_task * len(self.target_tasks)
        if self.exclude_previous and self.rounds * self.queries_per_round > pool:
            raise ValueError(
                f"queries_per_round: {self.rounds} rounds x {self.queries_per_round} picks "
                f"without repeats need more than the {pool} pool candidates"
            )
        for i, arm in enumerate(self.arms):
            if arm.strategy == "amf" and self.queries_per_round > len(self.target_tasks):
                raise ValueError(
                    f"arms.{i}.strategy: 'amf' prefills one demonstration per task in its first "
                    f"round, so queries_per_round ({self.queries_per_round}) may not exceed the "
                    f"{len(self.target_tasks)} target tasks"
                )
        self._check_ablations(names)
        if self.policy.kind == "smolvla":
            self._check_smolvla()
        overlap = set(self.target_tasks) & set(self.pretrain_tasks)
        if overlap:
            raise ValueError(f"pretrain_tasks: overlap with target_tasks {sorted(overlap)}")
        return self

    def _check_ablations(self, names: list[str]) -> None:
        sizes = self.calibration_ensemble_sizes
        if sizes:
            if "calibration" not in self.experiments:
                raise ValueError(
                    "calibration_ensemble_sizes: needs 'calibration' in experiments (it adds "
                    "rows to the calibration of the same rounds)"
                )
            smallest = min(self.members_of(a) for a in self.arms)
            if list(sizes) != sorted(set(sizes)) or sizes[0] < 2 or sizes[-1] > smallest:
                raise ValueError(
                    f"calibration_ensemble_sizes: increasing sizes in 2..{smallest} (the "
                    f"smallest trained ensemble: the first M of its members), got {list(sizes)}"
                )
        k = self.calibration_laplace_samples
        if k:
            if "calibration" not in self.experiments:
                raise ValueError(
                    "calibration_laplace_samples: needs 'calibration' in experiments (it adds "
                    "a row to the calibration of the same rounds)"
                )
            if k < 2:
                raise ValueError(
                    f"calibration_laplace_samples: VFD needs >= 2 posterior samples, got {k}"
                )
            if self.policy.kind != "default":
                raise ValueError(
                    "calibration_laplace_samples: fitted in the run for policy.kind 'default' "
                    "only (a SmolVLA member's fit needs held-out folders: uqvla fit-laplace)"
                )
        pp = self.paraphrase
        if ("paraphrase" in self.experiments) != (pp is not None):
            raise ValueError(
                "paraphrase: the 'paraphrase' experiment and the paraphrase section go together"
            )
        if pp is not None:
            if pp.arm is not None and pp.arm not in names:
                raise ValueError(f"paraphrase.arm: {pp.arm!r} is not an arm ({names})")
            if self.evaluation.paraphrase:
                raise ValueError(
                    "paraphrase: compares instruction variants against the canonical one; "
                    "evaluation.paraphrase (one variant for the whole run) contradicts it"
                )

    def _check_smolvla(self) -> None:
        """What the controller computes from the default policy's own encodings (AMF's
        gradient embeddings, RND-OE's predictor) has no SmolVLA counterpart here."""
        for i, arm in enumerate(self.arms):
            if arm.strategy == "amf":
                raise ValueError(
                    f"arms.{i}.strategy: 'amf' embeds demonstrations with the default policy's "
                    "last layer; policy.kind 'smolvla' members have no such embedding"
                )
        if "failure" in self.experiments and "rnd_oe" in self.failure.estimators:
            raise ValueError(
                "failure.estimators: 'rnd_oe' is fitted on the default policy's encodings; "
                "with policy.kind 'smolvla' list the others, e.g. "
                f"{[e for e in MEMBER_ESTIMATORS if e != 'rnd_oe']}"
            )

    # ---- init-state id ranges (disjoint per use, all inside each task's stored pool) -----

    def init_ranges(self, num_init_states: int) -> dict[str, range]:
        """Init-state ids per use. Pool, evaluation, D_pre target demos and failure-calibration
        rollouts never share a state; failure *test* rollouts of the final policy start at the
        evaluation states (the paper rolls out the final policy on its evaluation states)."""
        sizes = {
            "pool": self.pool_size_per_task,
            "eval": self.evaluation.rollouts_per_task,
            "pretrain": self.pretrain_target_demos_per_task,
        }
        fd = "failure" in self.experiments
        pp = self.paraphrase.rollouts_per_task if self.paraphrase else 0
        sizes["eval"] = max(sizes["eval"], pp)
        if fd:
            sizes["eval"] = max(sizes["eval"], self.failure.test_rollouts_per_task)
            sizes["failure_calibration"] = self.failure.calibration_budget
        out, start = {}, 0
        for key, n in sizes.items():
            out[key] = range(start, start + n)
            start += n
        if start > num_init_states:
            raise ValueError(
                f"pool_size_per_task + evaluation/failure rollouts + pretrain target demos = "
                f"{start} init states per task, but the tasks store only {num_init_states}"
            )
        ev = out["eval"]
        out["eval"] = range(ev.start, ev.start + self.evaluation.rollouts_per_task)
        if fd:
            out["failure_test"] = range(ev.start, ev.start + self.failure.test_rollouts_per_task)
        if pp:  # the final policy under each instruction variant, on the evaluation states
            out["paraphrase"] = range(ev.start, ev.start + pp)
        return out

    def arm(self, name: str) -> ArmConfig:
        return next(a for a in self.arms if a.name == name)

    def members_of(self, arm: ArmConfig) -> int:
        return arm.members or self.members


def load_config(path: str | Path) -> ExperimentConfig:
    """Parse and validate a config file (.yaml / .yml / .json)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"config: no such file {path}")
    text = path.read_text()
    if path.suffix in (".yaml", ".yml"):
        import yaml

        data = yaml.safe_load(text)
    else:
        data = json.loads(text)
    if not isinstance(data, dict):
        raise ValueError(f"config {path}: expected a mapping at the top level")
    return ExperimentConfig.model_validate(data)


# Ablation options a config that does not use them leaves out of config.json, so a folder
# started before they existed (e.g. runs/libero_small) still matches its config and resumes.
_OMITTED_WHEN_UNUSED = {
    "calibration_ensemble_sizes": [],
    "calibration_laplace_samples": 0,
    "paraphrase": None,
}
# Fields added after run folders existed: left out of config.json at these values, so a folder
# started before them still resumes (its config.json must match the rerun's text).
_ADDED_LATER = {
    ("policy", "kind"): "default",
    ("policy", "checkpoint"): None,
    ("service", "device"): "cpu",
    ("executor", "overlap_pool_renders"): True,
}
# Added later too, but written into config.json for a while: a folder may hold them or not, and
# either resumes (config_matches). A folder without them ran with these defaults, so only these
# values count as equal to a missing key.
_ADDED_LATER_WRITTEN = {
    ("executor", "overlap_pool_scores"): True,
    ("service", "torch_threads"): None,
}


def _without_defaults(data: dict, added: dict) -> dict:
    for key, unused in _OMITTED_WHEN_UNUSED.items():
        if key in data and data[key] == unused:
            del data[key]
    for (section, key), value in added.items():
        if key in data.get(section, {}) and data[section][key] == value:
            del data[section][key]
    return data


def config_to_json(config: ExperimentConfig) -> str:
    data = _without_defaults(config.model_dump(mode="json"), _ADDED_LATER)
    return json.dumps(data, indent=2, sort_keys=True) + "\n"


def config_matches(stored_text: str, config: ExperimentConfig) -> bool:
    """Whether a folder's config.json is this config, whichever later fields it was written with."""
    if stored_text == config_to_json(config):
        return True
    try:
        stored = json.loads(stored_text)
    except ValueError:
        return False
    if not isinstance(stored, dict):
        return False
    added = {**_ADDED_LATER, **_ADDED_LATER_WRITTEN}
    current = _without_defaults(config.model_dump(mode="json"), added)
    return _without_defaults(stored, added) == current
