"""Laplace rows of the calibration report: the same candidates scored by a Laplace ensemble.

A Laplace ensemble directory (``"kind": "laplace"``, ``uqvla fit-laplace``) holds K posterior
samples of one member's last layer. Scoring a round's pool candidates with it in process, with
the seeds the service used for the two-member ensemble (candidate i: seed base + i), gives
task uncertainties under the key ``"laplace:<estimator>"`` in the round manifest's
``uncertainty``; ``calibration_report`` reports every such key as one more estimator row,
paired with VFD by seed and round (the same candidates, the same success rates).

With ``calibration_laplace_samples: K`` a run does this itself (``laplace_scores``): after each
round's evaluation, member 0 of the round's ensemble is fitted on the data that ensemble was
trained on (D_pre, plus D_new from round 1), the prior precision on the last fifth of those
episodes, and written next to the ensemble as ``<ensemble>-laplace``.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path

from uqvla.controller.task_scores import members_task_uncertainty
from uqvla_client.types import Observation

log = logging.getLogger("uqvla.controller")

PREFIX = "laplace:"  # uncertainty keys of a Laplace source: "laplace:vfd", "laplace:gu", ...


def laplace_task_uncertainty(
    laplace_dir: str | Path,
    observations: Sequence[Observation],
    task_ids: Sequence[str],
    *,
    estimators: Sequence[str] = ("vfd",),
    num_samples: int = 5,
    num_steps: int = 10,
    seed_base: int = 0,
) -> dict[str, dict[str, float]]:
    """{"laplace:<est>": {task: mean score of its candidates}} over the Laplace samples."""
    from uqvla.ensemble import load_ensemble

    return members_task_uncertainty(
        load_ensemble(laplace_dir).members,
        observations,
        task_ids,
        prefix=PREFIX,
        estimators=estimators,
        num_samples=num_samples,
        num_steps=num_steps,
        seed_base=seed_base,
    )


def laplace_dir_of(ens_dir: Path) -> Path:
    return ens_dir.with_name(ens_dir.name + "-laplace")


def laplace_scores(ctx, ens_dir: Path, data_roots: Sequence[Path], cands: list) -> dict:
    """{"laplace:vfd": {task: U_k}} of the round's Laplace ensemble (none configured: {}).

    The fit is kept (``laplace_dir_of(ens_dir)``, its manifest written last), so a resumed
    round scores the same posterior samples again instead of refitting."""
    cfg = ctx.config
    k = cfg.calibration_laplace_samples
    if not k:
        return {}
    from uqvla.controller.pool import load_observation
    from uqvla.ensemble import MANIFEST

    out = laplace_dir_of(ens_dir)
    if not (out / MANIFEST).exists():
        _fit(ens_dir, [str(r) for r in data_roots], out, k)
    observations = [
        load_observation(ctx.pool_dir / f"{c.candidate_id}.npz", c.task_id) for c in cands
    ]
    return laplace_task_uncertainty(
        out,
        observations,
        [c.task_id for c in cands],
        num_samples=cfg.service.num_samples,
        num_steps=cfg.service.num_steps,
    )


def _fit(ens_dir: Path, data_roots: list[str], out: Path, samples: int) -> None:
    import json

    from uqvla.ensemble import load_ensemble
    from uqvla.policies.laplace.members import save_laplace_ensemble
    from uqvla.training.laplace_cli import fit_default_member

    base = load_ensemble(ens_dir).members[0]
    fit = fit_default_member(base, data_roots)
    save_laplace_ensemble(base, fit.posterior, out, out.name, samples)
    log.info("Laplace fit of %s member 0: %s", ens_dir.name, json.dumps(fit.summary()))


def source_rows(runs: dict[str, list], known: Sequence[str]) -> list[str]:
    """The ``PREFIX`` keys any manifest's uncertainty holds, beyond ``known`` (sorted).

    ``runs``: run -> its round manifests (``uqvla.round_manifest.RoundManifest``)."""
    found = {
        key
        for ms in runs.values()
        for m in ms
        for key in (m.uncertainty or {})
        if key.startswith(PREFIX)
    }
    return sorted(found - set(known))
