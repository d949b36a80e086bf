"""The toy example end to end: data -> ensemble -> VFD and KL maps -> figure + JSON."""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch

from uqvla.metrics import pearson, spearman
from uqvla.toy.data import INNER_RADIUS, OUTER_RADIUS, sample_annulus, sample_targets
from uqvla.toy.maps import kl_map, make_grid, vfd_map
from uqvla.toy.model import EnsembleMLP
from uqvla.toy.plot import save_figure
from uqvla.toy.train import train_ensemble


@dataclass(frozen=True)
class ToyConfig:
    num_data: int = 4000  # N (paper)
    num_members: int = 5  # M (paper)
    hidden: int = 64
    depth: int = 3
    epochs: int = 300  # paper
    batch_size: int = 256  # paper
    lr: float = 2e-3
    grid_size: int = 41  # grid points per axis
    grid_extent: float = 2.0  # grid covers [-extent, extent]^2
    vfd_samples: int = 64  # B noise draws per member and grid point
    vfd_steps: int = 10  # N_s (paper)
    kl_samples: int = 32  # samples per member and grid point for the KL estimate
    kl_steps: int = 50  # Euler steps of the log-density ODE
    seed: int = 0
    # One intra-op thread: these ops are tiny, and on a shared 2-core machine a second
    # OpenMP thread made a training step ~50x slower (measured: 106 ms vs 1.9 ms).
    threads: int = 1

    @staticmethod
    def quick() -> ToyConfig:
        """A seconds-long smoke run (few epochs, coarse grid): for tests, not for the figure."""
        return replace(ToyConfig(), epochs=3, grid_size=7, vfd_samples=8, kl_samples=4, kl_steps=10)


def run_toy(
    cfg: ToyConfig, out_png: Path, out_json: Path | None = None, progress: bool = True
) -> dict:
    """Train, evaluate both maps, save the figure (and JSON); return the numbers."""
    previous_threads = torch.get_num_threads()
    torch.set_num_threads(cfg.threads)
    try:
        return _run(cfg, out_png, out_json, progress)
    finally:
        torch.set_num_threads(previous_threads)


def _run(cfg: ToyConfig, out_png: Path, out_json: Path | None, progress: bool) -> dict:
    torch.manual_seed(cfg.seed)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    gen = torch.Generator().manual_seed(cfg.seed)
    y = sample_annulus(cfg.num_data, gen)
    x = sample_targets(y, gen)
    model = EnsembleMLP(cfg.num_members, cfg.hidden, cfg.depth, seed=cfg.seed)
    losses = train_ensemble(
        model,
        x,
        y,
        epochs=cfg.epochs,
        batch_size=cfg.batch_size,
        lr=cfg.lr,
        seed=cfg.seed,
        progress=progress,
    )
    model.eval()
    timings["train_s"] = time.perf_counter() - t0

    axis, grid = make_grid(cfg.grid_size, cfg.grid_extent)
    t1 = time.perf_counter()
    vfd_values = vfd_map(
        model,
        grid,
        num_samples=cfg.vfd_samples,
        num_steps=cfg.vfd_steps,
        seed=cfg.seed + 1,
        progress=progress,
    )
    timings["vfd_s"] = time.perf_counter() - t1
    t2 = time.perf_counter()
    kl_values = kl_map(
        model,
        grid,
        num_samples=cfg.kl_samples,
        num_steps=cfg.kl_steps,
        seed=cfg.seed + 2,
        progress=progress,
    )
    timings["kl_s"] = time.perf_counter() - t2

    v, k = vfd_values.numpy(), kl_values.numpy()
    radius = np.linalg.norm(grid.numpy(), axis=1)
    inside = (radius >= INNER_RADIUS) & (radius <= OUTER_RADIUS)
    rho = spearman(v, k)

    def region_mean(values: np.ndarray, mask: np.ndarray) -> float | None:
        return float(values[mask].mean()) if mask.any() else None  # coarse grids may miss it

    size = cfg.grid_size
    save_figure(axis.numpy(), v.reshape(size, size), k.reshape(size, size), rho, out_png)
    timings["total_s"] = time.perf_counter() - t0
    result = {
        "spearman_vfd_vs_kl": rho,
        "pearson_vfd_vs_kl": pearson(v, k),
        "pearson_log_vfd_vs_kl": pearson(np.log(v), np.log(np.maximum(k, 1e-12))),
        "vfd_mean_on_annulus": region_mean(v, inside),
        "vfd_mean_off_annulus": region_mean(v, ~inside),
        "kl_mean_on_annulus": region_mean(k, inside),
        "kl_mean_off_annulus": region_mean(k, ~inside),
        "final_train_loss": losses[-1],
        "timings_s": timings,
        "config": asdict(cfg),
        "figure": str(out_png),
    }
    if out_json is not None:
        out_json.parent.mkdir(parents=True, exist_ok=True)
        out_json.write_text(json.dumps(result, indent=2) + "\n")
    return result
