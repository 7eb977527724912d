"""Pictures of recorded episodes for those who don't open a viewer: top and side views.

Each episode's ball path (solid, a dot at the launch) and paddle path (dashed, a square at the
start) are drawn from above (x–y) and from
the side (x–z) with the table, the net and the landing point, coloured by the outcome. The figure
is built with ``matplotlib.figure.Figure`` directly (no pyplot, no display needed).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Rectangle

from tabletennis.io.plots import save_figure
from tabletennis.physics.constants import (
    NET_HEIGHT,
    NET_LENGTH,
    TABLE_HEIGHT,
    TABLE_LENGTH,
    TABLE_WIDTH,
)

#: Colour per outcome name; other names cycle through ``_OTHER_COLOURS``.
OUTCOME_COLOURS = {
    "RETURNED": "#2ca02c",
    "MISS": "#7f7f7f",
    "NET": "#d62728",
    "OUT": "#ff7f0e",
    "OWN_HALF": "#9467bd",
    "DOUBLE_TOUCH": "#8c564b",
    "ARM_COLLISION": "#e377c2",
    "INVALID": "#17becf",
    "TIMEOUT": "#bcbd22",
    "ROBOT_TOUCH": "#393b79",
}
_OTHER_COLOURS = ("#1f77b4", "#aec7e8", "#ffbb78", "#98df8a")


def outcome_colour(label: str) -> str:
    """The colour used for an outcome name."""
    if label in OUTCOME_COLOURS:
        return OUTCOME_COLOURS[label]
    return _OTHER_COLOURS[sum(map(ord, label)) % len(_OTHER_COLOURS)]


def _draw_table_top(ax) -> None:
    ax.add_patch(
        Rectangle(
            (-TABLE_LENGTH / 2, -TABLE_WIDTH / 2),
            TABLE_LENGTH,
            TABLE_WIDTH,
            facecolor="#1f4e79",
            alpha=0.25,
            edgecolor="#1f4e79",
        )
    )
    ax.plot([0, 0], [-NET_LENGTH / 2, NET_LENGTH / 2], color="k", lw=2, label="_net")
    ax.set_ylabel("y [m]")
    ax.set_title("from above", loc="left", fontsize=10)


def _draw_table_side(ax) -> None:
    ax.plot(
        [-TABLE_LENGTH / 2, TABLE_LENGTH / 2],
        [TABLE_HEIGHT, TABLE_HEIGHT],
        color="#1f4e79",
        lw=3,
    )
    ax.plot([0, 0], [TABLE_HEIGHT, TABLE_HEIGHT + NET_HEIGHT], color="k", lw=2)
    ax.axhline(0.0, color="#555555", lw=1)
    ax.set_xlabel("x [m] (robot at +x)")
    ax.set_ylabel("z [m]")
    ax.set_title("from the side", loc="left", fontsize=10)


def _limits(ball: Sequence[np.ndarray], paddle: Sequence[np.ndarray]) -> tuple[np.ndarray, ...]:
    """Lower and upper corners (x, y, z) that hold the table and the paths, within a sane room."""
    points = [np.asarray(p, dtype=float).reshape(-1, 3) for p in (*ball, *paddle)]
    points.append(np.array([[-TABLE_LENGTH / 2, -TABLE_WIDTH / 2, -0.05]]))
    points.append(np.array([[TABLE_LENGTH / 2, TABLE_WIDTH / 2, TABLE_HEIGHT + NET_HEIGHT]]))
    allp = np.concatenate(points)
    allp = allp[np.all(np.isfinite(allp), axis=1)]
    lo = np.maximum(allp.min(axis=0), [-4.0, -2.5, -0.05]) - [0.15, 0.15, 0.0]
    hi = np.minimum(allp.max(axis=0), [4.0, 2.5, 3.0]) + 0.15
    return lo, hi


def episode_figure(
    ball: Sequence[np.ndarray],
    paddle: Sequence[np.ndarray],
    labels: Sequence[str],
    landing_points: np.ndarray | None = None,
    *,
    title: str | None = None,
) -> Figure:
    """Draw episodes from above and from the side.

    Args:
        ball: One (T_k, 3) array of ball positions per episode.
        paddle: One (T_k, 3) array of paddle positions per episode (may be empty).
        labels: Outcome name per episode.
        landing_points: (N, 3) landing points (NaN rows are skipped), or None.
        title: Figure title.

    Returns:
        The figure (save it with ``fig.savefig``).
    """
    if not (len(ball) == len(paddle) == len(labels)):
        raise ValueError("ball, paddle and labels need one entry per episode")
    lo, hi = _limits(ball, paddle)
    span = hi - lo
    width = 10.0  # inches of plot width for the x range; both views at the same scale
    fig = Figure(
        figsize=(width + 2.2, width * (span[1] + span[2]) / span[0] + 1.6), layout="constrained"
    )
    top, side = fig.subplots(2, 1, height_ratios=[span[1], span[2]], sharex=True)
    for ax, (a, b) in ((top, (0, 1)), (side, (0, 2))):
        ax.set_xlim(lo[a], hi[a])
        ax.set_ylim(lo[b], hi[b])
        ax.set_aspect("equal", adjustable="box")
    _draw_table_top(top)
    _draw_table_side(side)
    for k, label in enumerate(labels):
        colour = outcome_colour(label)
        b = np.asarray(ball[k], dtype=float).reshape(-1, 3)
        p = np.asarray(paddle[k], dtype=float).reshape(-1, 3)
        top.plot(b[:, 0], b[:, 1], color=colour, lw=1.2, alpha=0.9)
        side.plot(b[:, 0], b[:, 2], color=colour, lw=1.2, alpha=0.9)
        if len(b):
            top.plot(b[0, 0], b[0, 1], "o", color=colour, ms=3)
            side.plot(b[0, 0], b[0, 2], "o", color=colour, ms=3)
        if len(p):
            top.plot(p[:, 0], p[:, 1], "--", color=colour, lw=1.0, alpha=0.7)
            side.plot(p[:, 0], p[:, 2], "--", color=colour, lw=1.0, alpha=0.7)
            top.plot(p[0, 0], p[0, 1], "s", color=colour, ms=3, alpha=0.7)
            side.plot(p[0, 0], p[0, 2], "s", color=colour, ms=3, alpha=0.7)
        if landing_points is not None and np.all(np.isfinite(landing_points[k])):
            x, y, z = landing_points[k]
            top.plot(x, y, "x", color=colour, ms=8, mew=2)
            side.plot(x, z, "x", color=colour, ms=8, mew=2)
    counts: dict[str, int] = {}
    for label in labels:
        counts[label] = counts.get(label, 0) + 1
    handles = [
        Line2D([], [], color=outcome_colour(name), lw=2, label=f"{name} ({n})")
        for name, n in counts.items()
    ]
    handles += [
        Line2D([], [], color="k", lw=1.2, label="ball"),
        Line2D([], [], color="k", ls="--", lw=1.0, marker="s", ms=3, label="paddle"),
        Line2D([], [], color="k", marker="x", ls="", label="landing"),
    ]
    top.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    fig.suptitle(title or f"{len(labels)} recorded episodes")
    return fig


def save_episode_figure(
    path: str | Path,
    ball: Sequence[np.ndarray],
    paddle: Sequence[np.ndarray],
    labels: Sequence[str],
    landing_points: np.ndarray | None = None,
    *,
    title: str | None = None,
    dpi: int = 120,
) -> Path:
    """Draw the episodes (see :func:`episode_figure`) and save the picture; returns its path."""
    fig = episode_figure(ball, paddle, labels, landing_points, title=title)
    return save_figure(fig, path, dpi=dpi)
