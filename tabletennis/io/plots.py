"""Matplotlib figures of the gating experiments: learning curves (headless, Agg backend)."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from tabletennis.io.files import atomic_output

#: The paper's table-tennis success rates (Peters et al. 2010): poor start, its plateau, best.
PAPER_RATES = {"paper start 24%": 0.24, "paper plateau 39%": 0.39, "paper best 59%": 0.59}


def save_figure(fig: Any, path: str | os.PathLike, *, dpi: int = 110) -> Path:
    """Write a matplotlib figure as a PNG, atomically (a kill leaves no torn picture)."""
    with atomic_output(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=dpi, format="png")
    return Path(path)


def save_image(path: str | os.PathLike, image: np.ndarray) -> Path:
    """Write an RGB image (H, W, 3) uint8 as a PNG, atomically."""
    plt = _pyplot()
    with atomic_output(path, suffix=".png") as tmp:
        plt.imsave(tmp, image, format="png")
    return Path(path)


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def learning_curve(
    metrics: Sequence[Mapping[str, Any]], path: str | os.PathLike, *, title: str = ""
) -> None:
    """Success rate (with its 95% interval), entropy and KL per iteration of one run, as a PNG."""
    plt = _pyplot()
    it = np.array([m["iteration"] for m in metrics])
    rate = np.array([m["success_rate"] for m in metrics])
    ci = np.array([m.get("ci95", [r, r]) for m, r in zip(metrics, rate, strict=True)])
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    ax = axes[0]
    ax.fill_between(it, ci[:, 0], ci[:, 1], alpha=0.25)
    ax.plot(it, rate, marker=".")
    ax.set(xlabel="iteration", ylabel="success rate", ylim=(0, 1), title=title or "success")
    axes[1].plot(it, [m["entropy"] for m in metrics], marker=".")
    axes[1].set(xlabel="iteration", ylabel="mean gating entropy (nats)", title="entropy")
    if all("kl" in m for m in metrics):  # REPS only: the KL of its sample weights
        axes[2].plot(it, [m["kl"] for m in metrics], marker=".", label="REPS weights KL")
    axes[2].plot(it, [m["gating_kl"] for m in metrics], marker=".", label="gating KL(new‖old)")
    axes[2].set(xlabel="iteration", ylabel="KL (nats)", title="KL per update")
    axes[2].legend(fontsize=8)
    for a in axes:
        a.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)


def experiment_curves(
    curves: Mapping[str, np.ndarray],
    path: str | os.PathLike,
    *,
    ceiling: float | None = None,
    title: str = "",
    episodes_per_iteration: int | None = None,
) -> None:
    """Mean success rate ± one standard deviation over seeds per setting, with reference lines.

    Args:
        curves: label → (seeds, iterations) array of per-iteration success rates.
        path: output PNG.
        ceiling: the oracle success rate of the library (a dashed line), if known.
        title: the figure title.
        episodes_per_iteration: when given, the x axis is the number of episodes played.
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 5))
    scale = episodes_per_iteration or 1
    for label, arr in curves.items():
        arr = np.atleast_2d(np.asarray(arr, dtype=float))
        mean, std = arr.mean(axis=0), arr.std(axis=0)
        x = np.arange(arr.shape[1]) * scale
        (line,) = ax.plot(x, mean, label=f"{label} (n={arr.shape[0]})")
        ax.fill_between(x, mean - std, mean + std, color=line.get_color(), alpha=0.2)
    for name, value in PAPER_RATES.items():
        ax.axhline(value, color="grey", ls=":", lw=1)
        ax.text(0, value + 0.005, name, color="grey", fontsize=7)
    if ceiling is not None:
        ax.axhline(ceiling, color="k", ls="--", lw=1)
        ax.text(0, ceiling + 0.005, f"oracle ceiling {ceiling:.0%}", fontsize=7)
    xlabel = "episodes" if episodes_per_iteration else "iteration"
    ax.set(xlabel=xlabel, ylabel="success rate", ylim=(0, 1), title=title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    plt.close(fig)
