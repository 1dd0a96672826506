"""Per-point deviation maps: distances of a cloud to a reference, as a coloured PLY and a histogram."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from nerftwin.io.atomic import atomic_path
from nerftwin.io.ply import PointCloud, write_ply


def signed_deviation(
    xyz: np.ndarray, ref: np.ndarray, ref_normals: np.ndarray, distance: np.ndarray, match: np.ndarray
) -> np.ndarray:
    """Nearest-neighbour distance signed by the reference's normal: > 0 outside, < 0 inside.

    Args:
        xyz: (N, 3) points.
        ref: (M, 3) reference points.
        ref_normals: (M, 3) outward normals of the reference.
        distance: (N,) distance of each point to its nearest reference point.
        match: (N,) index of that reference point.

    Returns:
        (N,) signed distances (the sign of (x − nearest) · normal; 0 stays 0).
    """
    side = np.einsum("ij,ij->i", np.asarray(xyz, float) - ref[match], ref_normals[match])
    return np.sign(side) * distance


def deviation_colours(values: np.ndarray, vmax: float, colormap: str = "viridis") -> np.ndarray:
    """Colours of deviations on a matplotlib colormap over [0, vmax] (values above are clipped).

    Args:
        values: (N,) non-negative deviations.
        vmax: deviation mapped to the top of the colormap (> 0).

    Returns:
        (N, 3) uint8 RGB.
    """
    from matplotlib import colormaps

    t = np.clip(np.asarray(values, float) / (vmax if vmax > 0 else 1.0), 0.0, 1.0)
    return (np.asarray(colormaps[colormap](t))[:, :3] * 255.0 + 0.5).astype(np.uint8)


def write_heatmap(
    path: str | os.PathLike[str], xyz: np.ndarray, deviation: np.ndarray, vmax: float, signed: np.ndarray | None = None
) -> Path:
    """Write a deviation heatmap PLY: the points, coloured by deviation, with the values as properties.

    Args:
        path: output ``.ply``.
        xyz: (N, 3) points.
        deviation: (N,) distance of each point to the reference (property ``deviation``).
        vmax: deviation shown as the top colour.
        signed: optional (N,) signed deviation (property ``signed_deviation``).
    """
    extra = {"deviation": np.asarray(deviation, np.float32)}
    if signed is not None:
        extra["signed_deviation"] = np.asarray(signed, np.float32)
    return write_ply(path, PointCloud(xyz=xyz, rgb=deviation_colours(deviation, vmax), extra=extra))


def histogram_path(heatmap: str | os.PathLike[str]) -> Path:
    """Where the histogram of a heatmap goes: beside it, ``<stem>_histogram.png``."""
    heatmap = Path(heatmap)
    return heatmap.with_name(f"{heatmap.stem}_histogram.png")


def plot_deviation_histogram(
    path: str | os.PathLike[str],
    d_ab: np.ndarray,
    d_ba: np.ndarray,
    tau: float,
    vmax: float,
    units: str = "the clouds' units",
) -> Path:
    """Histogram PNG of the two directions' nearest-neighbour distances, with τ and the means marked.

    Args:
        path: output ``.png``.
        d_ab: (N,) distance of each point of A to B.
        d_ba: (M,) distance of each point of B to A.
        tau: F-score threshold (a vertical line).
        vmax: right end of the plot (larger distances are counted in the last bin).
        units: axis label of the distances.
    """
    from matplotlib.figure import Figure

    top = max(vmax, tau) * 1.05
    bins = np.linspace(0.0, top, 61)
    figure = Figure(figsize=(7, 4), dpi=120)
    axes = figure.add_subplot()
    for values, label, colour in ((d_ab, "A → B (accuracy)", "tab:blue"), (d_ba, "B → A (completeness)", "tab:orange")):
        weights = np.full(len(values), 100.0 / max(len(values), 1))
        axes.hist(
            np.clip(values, 0.0, top),
            bins=bins,
            weights=weights,
            histtype="step",
            linewidth=1.5,
            color=colour,
            label=f"{label}, mean {np.mean(values):.4g}",
        )
        axes.axvline(float(np.mean(values)), color=colour, linestyle=":", linewidth=1)
    axes.axvline(tau, color="black", linestyle="--", linewidth=1, label=f"τ = {tau:g}")
    axes.set_xlabel(f"distance to the nearest point of the other cloud ({units}; last bin: ≥ {top:.3g})")
    axes.set_ylabel("points (%)")
    axes.set_title("Deviation histogram")
    axes.legend(fontsize=8)
    figure.tight_layout()
    with atomic_path(path) as tmp:
        figure.savefig(tmp, format="png")
    return Path(path)
