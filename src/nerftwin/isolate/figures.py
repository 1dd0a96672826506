"""Pictures of the isolate stage: HSV histograms with the chosen ranges (the paper's Fig. 7) and
the objects found, seen from above and from the front (matplotlib PNG, written atomically)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from nerftwin.io.atomic import atomic_path
from nerftwin.isolate.cluster import NOISE
from nerftwin.isolate.colour import H_MAX, SV_MAX, HSVRange, hsv_histograms

_MAX_PLOTTED = 60_000


def plot_hsv_histograms(hsv: np.ndarray, thresholds: HSVRange, path: str | os.PathLike[str]) -> Path:
    """Save H, S and V histograms of all points with the backdrop ranges shaded.

    Args:
        hsv: (N, 3) uint8 HSV colours (OpenCV scale).
        thresholds: the ranges to mark.
        path: PNG to write.
    """
    import matplotlib.colors as mcolors
    from matplotlib.figure import Figure

    hists = hsv_histograms(hsv)
    fig = Figure(figsize=(12, 3.6), dpi=110)
    axes = fig.subplots(1, 3)
    kind = "auto" if thresholds.auto else "given"
    for ax, key, name, top in zip(axes, "hsv", ("Hue", "Saturation", "Value"), (H_MAX, SV_MAX, SV_MAX)):
        counts = hists[key]
        edges = np.arange(len(counts) + 1) - 0.5
        ax.stairs(counts, edges, fill=True, color=(0.35, 0.35, 0.4), lw=0)
        if key == "h":  # a strip of the hues themselves under the axis
            strip = mcolors.hsv_to_rgb(
                np.stack([np.arange(180) / 180.0, np.full(180, 0.8), np.full(180, 0.9)], axis=1)
            )[None]
            ax.imshow(strip, extent=(-0.5, top + 0.5, -0.06 * counts.max(), 0), aspect="auto", interpolation="nearest")
            ax.set_ylim(-0.06 * counts.max(), 1.05 * counts.max())
        lo, hi = getattr(thresholds, key)
        spans = [(lo, hi)] if lo <= hi else [(lo, top), (0, hi)]
        for a, b in spans:
            ax.axvspan(a - 0.5, b + 0.5, color="tab:green", alpha=0.18, lw=0)
            ax.axvline(a - 0.5, color="tab:green", lw=1.2)
            ax.axvline(b + 0.5, color="tab:green", lw=1.2)
        ax.set_xlim(-0.5, top + 0.5)
        ax.set_title(f"{name}: backdrop [{lo}, {hi}] ({kind})", fontsize=10)
        ax.set_xlabel(f"{name} (OpenCV 8-bit, 0–{top})")
        ax.set_ylabel("points")
    fig.suptitle(f"HSV histograms of {len(hsv):,} points; shaded: the backdrop colour removed", fontsize=11)
    fig.tight_layout()
    return _save(fig, path)


def object_colours(n_objects: int) -> np.ndarray:
    """(n_objects, 3) float RGB in [0, 1]: object k's colour in the clusters picture (tab10; tab20 past ten)."""
    from matplotlib import colormaps

    cmap = colormaps["tab10" if n_objects <= 10 else "tab20"]
    return np.array([cmap(k % cmap.N)[:3] for k in range(n_objects)], dtype=np.float64).reshape(-1, 3)


def plot_clusters(
    xyz: np.ndarray, objects: np.ndarray, background: np.ndarray, path: str | os.PathLike[str], seed: int = 0
) -> Path:
    """Save a top view (x–y) of the whole cloud and top and front (x–z) close-ups of the objects found.

    Args:
        xyz: (N, 3) positions.
        objects: (N,) object index, ``NOISE`` for none.
        background: (N,) bool, backdrop-coloured points (drawn faintly).
        path: PNG to write.
        seed: subsampling seed (at most 60 000 points are drawn).
    """
    from matplotlib.figure import Figure

    rng = np.random.default_rng(seed)
    pick = (
        rng.choice(len(xyz), size=min(len(xyz), _MAX_PLOTTED), replace=False)
        if len(xyz)
        else np.zeros(0, dtype=np.int64)
    )
    in_object = objects != NOISE
    # Every object point is worth drawing; subsample the rest.
    pick = np.union1d(pick[~in_object[pick]], np.flatnonzero(in_object)[:_MAX_PLOTTED])
    p, o, b = xyz[pick], objects[pick], background[pick]
    n_objects = int(objects.max(initial=-1)) + 1
    colours = object_colours(n_objects)
    fig = Figure(figsize=(15, 5.0), dpi=110)
    axes = fig.subplots(1, 3)
    if n_objects:
        lo, hi = xyz[in_object].min(axis=0), xyz[in_object].max(axis=0)
        pad = 0.1 * float((hi - lo).max()) + 1e-9
        lo, hi = lo - pad, hi + pad
    views = (
        ((0, 1), "whole cloud, top view (x, y)", None),
        ((0, 1), "objects, top view (x, y)", 1),
        ((0, 2), "objects, front view (x, z)", 1),
    )
    for ax, ((i, j), title, zoom) in zip(axes, views):
        sel_view = np.ones(len(p), dtype=bool)
        if zoom and n_objects:
            sel_view = np.all((p >= lo) & (p <= hi), axis=1)
        sel = sel_view & b & (o == NOISE)
        ax.scatter(p[sel, i], p[sel, j], s=0.3, c=[(0.85, 0.9, 0.85)], label="backdrop colour", rasterized=True)
        sel = sel_view & ~b & (o == NOISE)
        ax.scatter(p[sel, i], p[sel, j], s=1.5, c=[(0.45, 0.45, 0.45)], label="noise / fragments", rasterized=True)
        for k in range(n_objects):
            sel = o == k
            ax.scatter(
                p[sel, i],
                p[sel, j],
                s=1.5,
                color=colours[k],
                label=f"object_{k:03d} ({int((objects == k).sum()):,})",
                rasterized=True,
            )
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("xyz"[i])
        ax.set_ylabel("xyz"[j])
    axes[2].legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, markerscale=6, frameon=False)
    fig.suptitle(f"{n_objects} object(s) isolated from {len(xyz):,} points", fontsize=11)
    fig.tight_layout()
    return _save(fig, path)


def _save(fig, path: str | os.PathLike[str]) -> Path:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    return Path(path)
