"""``uqvla fit-laplace``'s work (its flags: ``uqvla.cli_laplace``): a last-layer Laplace
ensemble directory from one trained member.

    uqvla fit-laplace --ensemble runs/x/v3 --member 0 --data D_pre [--heldout D_val] \\
        --out runs/x/v3-laplace --samples 8

Writes ``<out>/base`` (the member, unchanged), ``<out>/laplace.safetensors`` (the fitted
posterior) and, last and atomically, ``<out>/ensemble.json`` with ``"kind": "laplace"``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def run(args: argparse.Namespace) -> int:
    # torch and the policies load here, not at import: `uqvla --help` must stay light
    from uqvla.ensemble import load_ensemble
    from uqvla.policies.default import DefaultPolicy

    ens = load_ensemble(args.ensemble)
    if not 0 <= args.member < len(ens.members):
        raise SystemExit(f"--member: {args.member} not in [0, {len(ens.members)})")
    base = ens.members[args.member]
    out = Path(args.out)
    version = args.version or out.name
    if base.spec.kind == "lerobot.smolvla":
        from uqvla.training.laplace_smolvla import fit_laplace_smolvla

        if not args.heldout:
            raise SystemExit("--heldout: SmolVLA members need held-out dataset folder(s)")
        fit = fit_laplace_smolvla(
            base, args.data, args.heldout, max_frames=args.max_frames, seed=args.seed
        )
        return _write(base, fit, out, version, args)
    if not isinstance(base, DefaultPolicy):
        raise SystemExit(f"--member: no Laplace fit for members of kind {base.spec.kind!r}")
    fit = fit_default_member(
        base,
        args.data,
        args.heldout,
        heldout_fraction=args.heldout_fraction,
        max_frames=args.max_frames,
        seed=args.seed,
    )
    return _write(base, fit, out, version, args)


def fit_default_member(
    base,
    data: list[str],
    heldout: list[str] | None = None,
    *,
    heldout_fraction: float = 0.2,
    max_frames: int = 2048,
    seed: int = 0,
):
    """The last-layer Laplace fit of a default-policy member on dataset folders ``data``; the
    prior precision is fitted on ``heldout`` folders, else on the last ``heldout_fraction`` of
    the episodes of ``data`` (``uqvla.training.laplace_fit``). Also the controller's
    (``uqvla.controller.laplace_rows``)."""
    from uqvla.training.dataset import concat_tables, load_frames
    from uqvla.training.laplace_fit import fit_laplace, split_episodes

    c = base.config

    def load(roots):
        tables = [
            load_frames(
                r, cameras=c.cameras, image_size=c.image_size, use_features=c.feature_dim > 0
            )
            for r in roots
        ]
        return concat_tables(tables)

    table = load(data)
    if heldout:
        both = concat_tables([table, load(heldout)])
        train_rows = list(range(len(table)))
        held_rows = list(range(len(table), len(both)))
        table = both
    else:
        train_rows, held_rows = split_episodes(table, heldout_fraction)
    return fit_laplace(base, table, train_rows, held_rows, max_frames=max_frames, seed=seed)


def _write(base, fit, out: Path, version: str, args: argparse.Namespace) -> int:
    from uqvla.policies.laplace.members import save_laplace_ensemble

    save_laplace_ensemble(
        base, fit.posterior, out, version, args.samples, args.seed, args.include_map
    )
    print(json.dumps(fit.summary()))
    print(f"wrote Laplace ensemble {version!r} ({args.samples} samples) to {out}")
    return 0
