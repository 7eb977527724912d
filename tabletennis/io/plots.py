"""Matplotlib figures of the gating experiments: learning curves, heat maps (headless, Agg)."""

from __future__ import annotations

import os
import textwrap
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from tabletennis.base.files import atomic_output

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


def _draw_curves(
    ax: Any,
    curves: Mapping[str, np.ndarray],
    *,
    ceiling: float | None,
    episodes_per_iteration: int | None,
    finals: Mapping[str, tuple[float, float, float]] | None = None,
) -> None:
    """Mean ± one standard deviation over seeds per label on ``ax``, with reference lines."""
    scale = episodes_per_iteration or 1
    # the final evaluations side by side after the last batch, so their bars do not overlap
    dodge = np.linspace(-0.4, 0.4, len(curves)) * scale if len(curves) > 1 else np.zeros(1)
    for k, (label, arr) in enumerate(curves.items()):
        arr = np.atleast_2d(np.asarray(arr, dtype=float))
        mean, std = arr.mean(axis=0), arr.std(axis=0)
        x = np.arange(arr.shape[1]) * scale
        (line,) = ax.plot(x, mean, label=f"{label} (n={arr.shape[0]})")
        ax.fill_between(x, mean - std, mean + std, color=line.get_color(), alpha=0.2)
        if finals and label in finals:  # the final gating's evaluation, after the last batch
            m, lo, hi = finals[label]
            ax.errorbar([arr.shape[1] * scale + dodge[k]], [m], yerr=[[m - lo], [hi - m]], fmt="o",
                        color=line.get_color(), capsize=3, ms=4)  # fmt: skip
    for name, value in PAPER_RATES.items():
        ax.axhline(value, color="grey", ls=":", lw=1)
        ax.text(0, value + 0.005, name, color="grey", fontsize=7)
    if ceiling is not None:
        ax.axhline(ceiling, color="k", ls="--", lw=1)
        ax.text(0, ceiling + 0.005, f"oracle {ceiling:.0%}", fontsize=7)
    xlabel = "episodes" if episodes_per_iteration else "iteration"
    ax.set(xlabel=xlabel, ylabel="success rate", ylim=(0, 1))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")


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
    _draw_curves(ax, curves, ceiling=ceiling, episodes_per_iteration=episodes_per_iteration)
    ax.set_title(title)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    plt.close(fig)


def curve_panels(
    panels: Mapping[str, Mapping[str, np.ndarray]],
    path: str | os.PathLike,
    *,
    ceilings: Mapping[str, float | None] | None = None,
    finals: Mapping[str, Mapping[str, tuple[float, float, float]]] | None = None,
    episodes_per_iteration: int | None = None,
    title: str = "",
) -> None:
    """One panel of ``experiment_curves`` per key of ``panels`` (e.g. per launcher), side by side.

    Args:
        panels: panel title → label → (seeds, iterations) success rates.
        path: output PNG.
        ceilings: panel title → the oracle's success rate there (a dashed line).
        finals: panel title → label → (mean, low, high) of the final gatings' evaluation,
            drawn as an error bar after the last iteration.
        episodes_per_iteration: when given, the x axis is the number of episodes played.
        title: the figure's title.
    """
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(panels), figsize=(6.5 * len(panels), 4.8), squeeze=False)
    for ax, (name, curves) in zip(axes[0], panels.items(), strict=True):
        _draw_curves(ax, curves, ceiling=(ceilings or {}).get(name),
                     episodes_per_iteration=episodes_per_iteration,
                     finals=(finals or {}).get(name))  # fmt: skip
        ax.set_title(name)
    if title:  # wrapped to the figure's width
        fig.suptitle(textwrap.fill(title, width=75 * len(panels)), fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    plt.close(fig)


def heat_maps(
    grids: Mapping[str, Mapping[str, np.ndarray]],
    path: str | os.PathLike,
    *,
    x_ticks: Sequence[Any],
    y_ticks: Sequence[Any],
    xlabel: str,
    ylabel: str,
    limits: Mapping[str, tuple[float, float]] | None = None,
    title: str = "",
) -> None:
    """A grid of annotated heat maps: one row per key of ``grids``, one column per quantity.

    Args:
        grids: row title → quantity (e.g. 'success', 'entropy') → (len(y_ticks), len(x_ticks))
            values; NaN cells (not run) are left blank.
        path: output PNG.
        x_ticks: the columns' values (e.g. episodes per iteration).
        y_ticks: the rows' values (e.g. ε).
        xlabel: the x axis' name.
        ylabel: the y axis' name.
        limits: quantity → (vmin, vmax) of its colour scale (default: the data's range).
        title: the figure's title.
    """
    plt = _pyplot()
    quantities = list(dict.fromkeys(q for row in grids.values() for q in row))
    fig, axes = plt.subplots(len(grids), len(quantities), squeeze=False,
                             figsize=(4.6 * len(quantities), 3.4 * len(grids)))  # fmt: skip
    for axrow, (row, values) in zip(axes, grids.items(), strict=True):
        for ax, quantity in zip(axrow, quantities, strict=True):
            data = np.asarray(values.get(quantity, np.nan), dtype=float)
            data = np.broadcast_to(data, (len(y_ticks), len(x_ticks)))
            vmin, vmax = (limits or {}).get(quantity, (None, None))
            image = ax.imshow(data, origin="lower", aspect="auto", vmin=vmin, vmax=vmax,
                              cmap="viridis")  # fmt: skip
            for (i, j), v in np.ndenumerate(data):
                if np.isfinite(v):
                    ax.text(j, i, f"{v:.2f}", ha="center", va="center", fontsize=7, color="w")
            ax.set_xticks(range(len(x_ticks)), [str(x) for x in x_ticks])
            ax.set_yticks(range(len(y_ticks)), [str(y) for y in y_ticks])
            ax.set(xlabel=xlabel, ylabel=ylabel, title=f"{row}: {quantity}")
            fig.colorbar(image, ax=ax, fraction=0.046, pad=0.04)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)
