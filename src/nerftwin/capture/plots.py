"""Pictures of the capture stage (matplotlib PNG): frame quality over time, the HSV threshold."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from nerftwin.io.atomic import atomic_path


def plot_frames(
    records: list[dict[str, Any]],
    path: str | os.PathLike[str],
    blur_ratio: float | None = None,
    max_misalignment: float | None = None,
    reference: np.ndarray | None = None,
) -> Path:
    """Sharpness and colour misalignment of every candidate, kept ones filled, dropped ones marked.

    Args:
        records: frames.json ``frames`` entries.
        reference: (N,) the median sharpness each candidate was compared to (drawn × blur_ratio).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = np.array([r["time_s"] if r["time_s"] is not None else i for i, r in enumerate(records)], dtype=float)
    xlabel = "time (s)" if records and records[0]["time_s"] is not None else "photo"
    sharp = np.array([r["sharpness"] for r in records], dtype=float)
    mis = np.array([np.nan if r["misalignment"] is None else r["misalignment"] for r in records], dtype=float)
    kept = np.array([r["kept"] for r in records], dtype=bool)
    fig, axes = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True, constrained_layout=True)
    axes[0].semilogy(x, np.maximum(sharp, 1e-3), color="0.6", lw=0.8)
    axes[0].scatter(x[kept], np.maximum(sharp[kept], 1e-3), s=14, color="tab:green", label="kept", zorder=3)
    for reason, colour in (
        ("blurry", "tab:red"),
        ("misaligned", "tab:purple"),
        ("overexposed", "tab:orange"),
        ("underexposed", "tab:brown"),
    ):
        pick = np.array([r["reason"] == reason for r in records], dtype=bool)
        if pick.any():
            axes[0].scatter(
                x[pick], np.maximum(sharp[pick], 1e-3), s=22, marker="x", color=colour, label=reason, zorder=4
            )
    if reference is not None and blur_ratio is not None:
        axes[0].semilogy(
            x,
            blur_ratio * np.asarray(reference),
            "--",
            color="tab:red",
            lw=0.8,
            label=f"{blur_ratio:g} × running median",
        )
    axes[0].set_ylabel("sharpness (var. of Laplacian)")
    axes[0].legend(fontsize=8, loc="best")
    axes[1].plot(x, mis, ".-", color="tab:purple", lw=0.8, ms=4)
    if max_misalignment is not None:
        axes[1].axhline(
            max_misalignment, ls="--", color="tab:purple", lw=0.8, label=f"threshold {max_misalignment:g} px"
        )
        axes[1].legend(fontsize=8, loc="best")
    axes[1].set_ylabel("colour misalignment (px)")
    axes[1].set_xlabel(xlabel)
    fig.suptitle(f"{int(kept.sum())} of {len(records)} candidate frames kept")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return Path(path)


def plot_hsv(
    hue_histogram: np.ndarray | None,
    lower: tuple[int, int, int],
    upper: tuple[int, int, int],
    example: np.ndarray,
    mask: np.ndarray,
    filled: np.ndarray,
    path: str | os.PathLike[str],
) -> Path:
    """Hue histogram with the threshold's hue range, and one image | its mask | its filled copy.

    Args:
        hue_histogram: (180,) counts (None when the thresholds were given by hand).
        example: (H, W, 3) uint8 image; mask: (H, W) bool; filled: (H, W, 3) uint8.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import hsv_to_rgb

    fig = plt.figure(figsize=(10, 5.5), constrained_layout=True)
    grid = fig.add_gridspec(2, 3, height_ratios=[1, 1.3])
    ax = fig.add_subplot(grid[0, :])
    hues = np.arange(180)
    colours = hsv_to_rgb(np.stack([hues / 180.0, np.full(180, 0.8), np.full(180, 0.9)], axis=1))
    if hue_histogram is not None:
        ax.bar(hues, hue_histogram, width=1.0, color=colours)
        ax.set_yscale("log")
        ax.set_ylabel("pixels")
    spans = [(lower[0], upper[0] + 1)] if lower[0] <= upper[0] else [(lower[0], 180), (0, upper[0] + 1)]
    for lo, hi in spans:
        ax.axvspan(lo - 0.5, hi - 0.5, color="k", alpha=0.12)
    ax.set_xlim(-0.5, 179.5)
    ax.set_xlabel("hue (OpenCV scale 0–179)")
    ax.set_title(f"HSV range H {lower[0]}–{upper[0]}, S {lower[1]}–{upper[1]}, V {lower[2]}–{upper[2]}")
    for k, (image, title) in enumerate(
        ((example, "image"), (mask, "mask (white = kept)"), (filled, "background filled"))
    ):
        sub = fig.add_subplot(grid[1, k])
        sub.imshow(image, cmap="gray" if image.ndim == 2 else None, vmin=0, vmax=1 if image.ndim == 2 else None)
        sub.set_title(title, fontsize=9)
        sub.axis("off")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return Path(path)
