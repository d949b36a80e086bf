"""Side-by-side heatmaps of the VFD and KL maps with the training annulus outlined."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless: no display on servers / CI

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from uqvla.toy.data import INNER_RADIUS, OUTER_RADIUS  # noqa: E402


def _log10_positive(values: np.ndarray) -> np.ndarray:
    """log10 for display. Monte Carlo KL estimates near 0 are noisy and can dip below 0
    in-distribution, so values are floored at the 5th percentile of the positive ones."""
    positive = values[values > 0]
    floor = max(float(np.percentile(positive, 5)) if positive.size else 0.0, 1e-6)
    return np.log10(np.maximum(values, floor))


def save_figure(
    axis: np.ndarray, vfd: np.ndarray, kl: np.ndarray, spearman: float, path: Path
) -> None:
    """vfd, kl: (size, size) images (rows y2, columns y1)."""
    extent = (axis[0], axis[-1], axis[0], axis[-1])
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.4), constrained_layout=True)
    theta = np.linspace(0, 2 * np.pi, 200)
    panels = [
        (vfd, "VFD $u_e(y)$"),
        (kl, r"$\sum_i \mathrm{KL}(p^{\theta_i}(\cdot|y)\,\|\,q(\cdot|y))$"),
    ]
    for ax, (img, title) in zip(axes, panels, strict=True):
        im = ax.imshow(_log10_positive(img), origin="lower", extent=extent, cmap="viridis")
        for r in (INNER_RADIUS, OUTER_RADIUS):
            ax.plot(r * np.cos(theta), r * np.sin(theta), color="white", lw=0.8, ls="--")
        ax.set_title(title)
        ax.set_xlabel("$y_1$")
        ax.set_ylabel("$y_2$")
        fig.colorbar(im, ax=ax, label="log10")
    fig.suptitle(f"2-D toy example (annulus = training inputs), Spearman = {spearman:.3f}")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
