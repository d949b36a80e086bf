"""The round manifest: the one file format the controller writes and the reports and the
dashboard read (``<root>/runs/<arm>-seed<s>/round_XXX/manifest.json``).

One ``RoundManifest`` describes every key. The controller sets them all (``rounds.py``); a
hand-written manifest (an operator's own runs folder, the report tests) may carry any subset,
so every key is optional here and each reader says what it needs. Only the keys that were set
are written, in the order below, so a manifest read and written back is the same bytes
(``to_json``), and the manifests of a study that ran before this module existed still load.

A round is done once ``manifest.json`` exists (``stage == "done"``); while it runs, the same
model lives in ``manifest.partial.json`` with the finished stages in ``stages_done``.

A leaf module (no first-party imports), so the controller, the reports and the dashboard
adapter all import it without crossing a layer.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any, Literal, get_args

from pydantic import BaseModel, ConfigDict, Field, ValidationError

ManifestFormat = Literal["uqvla.round_manifest/1"]  # the one spelling of the format's id
MANIFEST_FORMAT: str = get_args(ManifestFormat)[0]
SCHEMA = 1
Stage = Literal["select", "collect", "train", "evaluate"]  # a round's stages, in order
STAGES: tuple[str, ...] = get_args(Stage)

# JSON has no NaN: the controller writes a non-finite number as null (controller/atomic.py).
Fraction = Annotated[float, Field(strict=True, ge=0.0, le=1.0)]
Number = Annotated[float, Field(strict=True)]


class _Part(BaseModel):
    model_config = ConfigDict(extra="allow")  # keys a newer writer adds are kept, not lost


class SelectedQuery(_Part):
    """One query of a round's selection (the service's ``Query``, as the manifest keeps it)."""

    query_id: str
    candidate_id: str
    task_id: str
    init_state_id: int
    score: Number = 0.0
    instruction: str = ""


class Selection(_Part):
    batch_id: str = ""
    ensemble_version: str = ""
    scores_cached: bool = False
    strategy: str = ""
    estimator: str = ""
    tau: Number = 0.0
    queries: list[SelectedQuery] = []
    task_scores: dict[str, Number | None] = {}
    task_weights: dict[str, Number | None] = {}
    diversity_features: str = ""  # Diversity selections: "vision_encoder:<kind>" | "pooled_pixels"
    amf_demos: dict[str, int] | None = None  # AMF selections: acquired demos per task embedded


class Collection(_Part):
    collected: list[str] = []  # query ids with a published demonstration
    missing: list[str] = []
    dataset: str = ""


class RoundManifest(_Part):
    """One round of one run (arm x seed). The field order is the on-disk key order."""

    model_config = ConfigDict(extra="allow", populate_by_name=True)

    format: ManifestFormat = MANIFEST_FORMAT
    schema_version: int = Field(SCHEMA, alias="schema")  # "schema" shadows a BaseModel method
    experiment: str | None = None
    run: str | None = None
    arm: dict[str, Any] | None = None  # the arm's config (controller ArmConfig, as JSON)
    seed: int | None = None
    round: int | None = None
    strategy: str | None = None
    estimator: str | None = None
    tau: Number | None = None
    stage: str = ""  # the last stage done, "done" once all are
    stages_done: list[Stage] = []
    timings: dict[str, Number] = {}  # "<stage>_s" -> seconds
    versions: dict[str, str] = {}  # "selected_with", "ensemble"
    selection: Selection | None = None
    collection: Collection | None = None
    training: dict[str, Any] | None = None  # controller/training.py's record of the fine-tune
    evaluation: dict[str, Any] | None = None  # controller/stages.py evaluate(): rollouts, SR
    per_task_success: dict[str, Fraction] | None = None
    macro_success: Fraction | None = None
    per_task_uncertainty: dict[str, Number | None] | None = None  # mean candidate score U_k
    uncertainty: dict[str, dict[str, Number | None]] | None = None  # estimator -> task -> U_k
    ensemble_version: str | None = None  # the version evaluated this round
    num_demos: int | None = None
    created_at: str | None = None  # set when the round is done, UTC "YYYY-MM-DDTHH:MM:SSZ"

    @property
    def done(self) -> bool:
        return self.stage == "done"

    @classmethod
    def parse(cls, data: Any, where: str = "manifest") -> RoundManifest:
        """Validate a decoded manifest; ValueError names the bad field (``a.b: message``)."""
        if not isinstance(data, dict):
            raise ValueError(f"{where} must be a JSON object, got {type(data).__name__}")
        try:
            return cls.model_validate(data)
        except ValidationError as exc:
            raise ValueError(f"{where}: {_describe(exc)}") from None

    @classmethod
    def load(cls, path: str | Path) -> RoundManifest:
        path = Path(path)
        try:
            data = json.loads(path.read_text("utf-8"))
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path}: not JSON ({exc})") from None
        return cls.parse(data, str(path))

    def to_json(self) -> dict[str, Any]:
        """The keys that were set, in field order, as JSON-ready Python values.

        Checked as the readers will check it (attribute assignment is not validated), so the
        controller never writes a manifest that its reports or the dashboard reject.
        """
        data = self.model_dump(by_alias=True, exclude_unset=True)
        type(self).parse(data, "manifest to write")
        return data


def _describe(exc: ValidationError) -> str:
    parts = []
    for err in exc.errors():
        field = ".".join(str(p) for p in err["loc"]) or "(root)"
        parts.append(f"{field}: {err['msg']}")
    return "; ".join(parts)
