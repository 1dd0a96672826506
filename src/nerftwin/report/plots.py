"""Figures people would rather look at than read (matplotlib, written atomically as PNG)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from nerftwin.io.atomic import atomic_path


def _figure(*args: Any, **kwargs: Any):  # noqa: ANN202 - matplotlib types
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt.figure(*args, **kwargs)


def save_figure(fig: Any, path: str | os.PathLike[str], dpi: int = 120) -> Path:
    """Save a matplotlib figure as PNG atomically and close it."""
    import matplotlib.pyplot as plt

    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, bbox_inches="tight", format="png")
    plt.close(fig)
    return Path(path)


def plot_contact_plan(
    points: np.ndarray, plan: dict[str, Any], path: str | os.PathLike[str], max_points: int = 20000
) -> Path:
    """3D scatter of the occupied points with the fitted line and the two waypoints."""
    rng = np.random.default_rng(0)
    shown = points if len(points) <= max_points else points[rng.choice(len(points), max_points, replace=False)]
    fig = _figure(figsize=(6, 6))
    ax = fig.add_subplot(projection="3d")
    ax.scatter(*shown.T, s=1, c="0.5", alpha=0.4, label=f"density > {plan['threshold']:g} ({plan['n_points']} points)")
    start, end = np.asarray(plan["waypoints"][0]), np.asarray(plan["waypoints"][1])
    ax.plot(*np.stack([start, end]).T, "r-", lw=2, label="contact path")
    ax.scatter(*np.stack([start, end]).T, c="r", s=40, depthshade=False)
    ax.text(*start, " start", color="r")
    ax.text(*end, " end", color="r")
    centroid = np.asarray(plan["centroid"])
    ax.scatter(*centroid, c="b", s=30, depthshade=False, label="centroid")
    everything = np.concatenate([shown, np.stack([start, end])])
    mid, half = everything.mean(axis=0), (everything.max(axis=0) - everything.min(axis=0)).max() / 2 + 1e-9
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] - half, mid[2] + half)
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_zlabel("z")
    ax.set_title(f"contact plan: variance {plan['variance']:.3g}")
    ax.legend(loc="upper left", fontsize=8)
    return save_figure(fig, path)
