"""The ``compare`` stage: two clouds or meshes → Chamfer, EMD, F-score, alignment, deviation map.

Order of work (001's protocol, then the scan-vs-CAD extras): load (sample meshes by area) →
normalise each cloud (``normalize``) → align A onto B (``align``) → trim the farthest points so
both have equal size (``trim_to_equal``) → distances. A is the cloud under test, B the reference.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from nerftwin.capture.pose_math import transform_points
from nerftwin.errors import InputError
from nerftwin.evaluate.align import ALIGN_INITS, ALIGN_METHODS, AlignResult, icp
from nerftwin.evaluate.clouds import (
    NORMALIZE_MODES,
    NearestIndex,
    chamfer_from_distances,
    check_points,
    fscore_from_distances,
    normalization,
    trim_to_equal,
)
from nerftwin.evaluate.emd import EMD_METHODS, earth_movers_distance

CHAMFER_DEFINITION = "mean_a min_b |a-b| + mean_b min_a |b-a| (Euclidean, 001)"
CHAMFER_SQUARED_DEFINITION = "mean_a min_b |a-b|^2 + mean_b min_a |b-a|^2"
EMD_DEFINITION = "mean Euclidean distance per point under the optimal transport plan (Wasserstein-1, uniform weights)"


@dataclass
class CompareConfig:
    """Options of ``nerftwin compare`` (the CLI flags have the same names with dashes)."""

    normalize: str = "none"
    """Per-cloud normalisation before comparing: ``none``, ``center`` (subtract the centroid) or
    ``unit`` (centre, then scale so the farthest point is at distance 1; 001 normalises)."""
    trim_to_equal: bool = False
    """Drop the larger cloud's points farthest from the origin until both have equal size (001)."""
    samples: int = 100_000
    """Points sampled uniformly by area on a mesh input."""
    seed: int = 0
    """Seed of mesh sampling, subsampling and random projections."""
    emd: str = "auto"
    """EMD method: ``auto`` (exact up to ``emd_exact_max_points``, else grid), ``exact``, ``grid``,
    ``sinkhorn``, ``sliced``, or ``none`` to skip it."""
    emd_exact_max_points: int = 3000
    """Largest cloud ``auto`` solves exactly (time and memory grow as N·M)."""
    emd_cells: int = 4096
    """Most occupied grid cells per cloud for the ``grid`` EMD."""
    sinkhorn_cells: int = 2048
    """Most occupied grid cells per cloud for the ``sinkhorn`` EMD."""
    sinkhorn_reg: float = 0.01
    """Entropic regularisation of ``sinkhorn``, as a fraction of the mean centroid distance."""
    sliced_projections: int = 200
    """Random directions of the ``sliced`` EMD."""
    fscore_tau: float = 0.01
    """F-score distance threshold τ, in the clouds' units (after normalisation)."""
    align: str = "none"
    """Align A onto B first: ``none``, ``icp`` (rigid) or ``sim3`` (rigid and uniform scale)."""
    align_init: str = "auto"
    """ICP start: ``identity``, ``pca`` (principal axes; frames differ) or ``auto`` (best of both)."""
    icp_max_iterations: int = 60
    """ICP iterations at most."""
    icp_max_points: int = 20_000
    """Points of A used to estimate the alignment (the transform is applied to all of them)."""
    icp_trim: float = 0.0
    """Fraction of the worst ICP pairs ignored each iteration (partial overlap, clutter)."""
    heatmap_max: float | None = None
    """Deviation shown as the top heatmap colour; default the 99th percentile of A → B."""
    drop_nonfinite: bool = False
    """Drop points with NaN or infinite coordinates instead of failing."""
    workers: int = -1
    """Threads for nearest-neighbour queries (-1: all cores)."""

    def validate(self) -> None:
        """Raise InputError on an option out of range."""
        if self.normalize not in NORMALIZE_MODES:
            raise InputError(f"--normalize must be one of {', '.join(NORMALIZE_MODES)}, got {self.normalize!r}")
        if self.emd not in EMD_METHODS + ("none",):
            raise InputError(f"--emd must be one of {', '.join(EMD_METHODS + ('none',))}, got {self.emd!r}")
        if self.align not in ALIGN_METHODS:
            raise InputError(f"--align must be one of {', '.join(ALIGN_METHODS)}, got {self.align!r}")
        if self.align_init not in ALIGN_INITS:
            raise InputError(f"--align-init must be one of {', '.join(ALIGN_INITS)}, got {self.align_init!r}")
        if not self.fscore_tau > 0:
            raise InputError(f"--fscore-tau must be > 0, got {self.fscore_tau}")
        if self.samples < 1:
            raise InputError(f"--samples must be at least 1, got {self.samples}")
        if self.emd_cells < 1 or self.sinkhorn_cells < 1:
            raise InputError("--emd-cells and --sinkhorn-cells must be at least 1")
        if self.heatmap_max is not None and not self.heatmap_max > 0:
            raise InputError(f"--heatmap-max must be > 0, got {self.heatmap_max}")


@dataclass
class CompareResult:
    """The report (JSON-ready ``summary``) and the per-point arrays behind it."""

    summary: dict
    """``{"chamfer", "emd", "fscore": {...}, "n_a", "n_b", ...}`` (DESIGN.md; keys only added)."""
    a: np.ndarray
    """(N, 3) A as compared (normalised, aligned, trimmed)."""
    b: np.ndarray
    """(M, 3) B as compared."""
    d_ab: np.ndarray
    """(N,) distance of each point of A to B (the deviation map)."""
    d_ba: np.ndarray
    """(M,) distance of each point of B to A."""
    signed_ab: np.ndarray | None = None
    """(N,) ``d_ab`` signed by B's normals (> 0 outside B), when B has normals."""
    alignment: AlignResult | None = None
    index_a: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    """(N,) indices of the compared points of A in its (finite) input."""


def _stats(values: np.ndarray) -> dict[str, float]:
    return {
        "mean": float(np.mean(values)),
        "median": float(np.median(values)),
        "p95": float(np.percentile(values, 95)),
        "max": float(np.max(values)),
    }


def compare_clouds(
    a: np.ndarray,
    b: np.ndarray,
    config: CompareConfig | None = None,
    b_normals: np.ndarray | None = None,
    on_step: Callable[[str], None] | None = None,
    labels: tuple[str, str] = ("A", "B"),
) -> CompareResult:
    """Compare cloud ``a`` (under test) with reference ``b``.

    Args:
        a: (N, 3) points.
        b: (M, 3) points.
        config: options (defaults: no normalisation, no alignment, EMD ``auto``, τ = 0.01).
        b_normals: optional (M, 3) normals of B (for the signed deviation).
        on_step: called with a short description before each long step (progress display).
        labels: how error messages name the two clouds (e.g. with their files).

    Returns:
        The summary and the per-point distances.
    """
    config = config or CompareConfig()
    config.validate()
    step = on_step or (lambda _: None)
    a_raw = np.asarray(a, dtype=np.float64)
    b_raw = np.asarray(b, dtype=np.float64)
    finite_a = np.isfinite(a_raw).all(axis=1) if a_raw.ndim == 2 else None
    finite_b = np.isfinite(b_raw).all(axis=1) if b_raw.ndim == 2 else None
    a_pts = check_points(a_raw, labels[0], config.drop_nonfinite)
    b_pts = check_points(b_raw, labels[1], config.drop_nonfinite)
    index_a = np.flatnonzero(finite_a)
    if b_normals is not None:
        b_normals = np.asarray(b_normals, dtype=np.float64)[finite_b]
    n_a_input, n_b_input = len(a_pts), len(b_pts)

    norm_a, norm_b = normalization(a_pts, config.normalize), normalization(b_pts, config.normalize)
    a_pts, b_pts = norm_a.apply(a_pts), norm_b.apply(b_pts)

    alignment = None
    if config.align != "none":
        step(f"aligning A to B ({config.align}, start {config.align_init})")
        alignment = icp(
            a_pts,
            b_pts,
            scale=config.align == "sim3",
            init=config.align_init,
            max_iterations=config.icp_max_iterations,
            max_points=config.icp_max_points,
            trim=config.icp_trim,
            seed=config.seed,
            workers=config.workers,
        )
        a_pts = transform_points(alignment.matrix, a_pts)

    trimmed = {"a": 0, "b": 0}
    if config.trim_to_equal:
        keep_a, keep_b = trim_to_equal(a_pts, b_pts)
        trimmed = {"a": len(a_pts) - len(keep_a), "b": len(b_pts) - len(keep_b)}
        a_pts, b_pts, index_a = a_pts[keep_a], b_pts[keep_b], index_a[keep_a]
        if b_normals is not None:
            b_normals = b_normals[keep_b]

    step(f"nearest neighbours ({len(a_pts)} ↔ {len(b_pts)} points)")
    d_ab, match_ab = NearestIndex(b_pts, config.workers).query(a_pts)
    d_ba, _ = NearestIndex(a_pts, config.workers).query(b_pts)
    cd = chamfer_from_distances(d_ab, d_ba)
    fs = fscore_from_distances(d_ab, d_ba, config.fscore_tau)
    signed = None
    if b_normals is not None:
        from nerftwin.evaluate.deviation import signed_deviation

        signed = signed_deviation(a_pts, b_pts, b_normals, d_ab, match_ab)

    emd_part: dict = {"emd": None, "emd_method": "none", "emd_error_bound": None, "emd_details": {}}
    if config.emd != "none":
        step(f"Earth Mover's distance ({config.emd})")
        emd = earth_movers_distance(
            a_pts,
            b_pts,
            config.emd,
            exact_max_points=config.emd_exact_max_points,
            cells=config.emd_cells,
            sinkhorn_cells=config.sinkhorn_cells,
            sinkhorn_reg=config.sinkhorn_reg,
            sliced_projections=config.sliced_projections,
            seed=config.seed,
        )
        emd_part = emd.as_dict()

    summary = {
        "chamfer": cd.chamfer,
        "emd": emd_part["emd"],
        "fscore": fs.as_dict(),
        "n_a": int(len(a_pts)),
        "n_b": int(len(b_pts)),
        "chamfer_definition": CHAMFER_DEFINITION,
        "chamfer_squared": cd.chamfer_squared,
        "chamfer_squared_definition": CHAMFER_SQUARED_DEFINITION,
        "chamfer_a_to_b": cd.a_to_b,
        "chamfer_b_to_a": cd.b_to_a,
        "emd_method": emd_part["emd_method"],
        "emd_definition": EMD_DEFINITION,
        "emd_error_bound": emd_part["emd_error_bound"],
        "emd_details": emd_part["emd_details"],
        "n_a_input": n_a_input,
        "n_b_input": n_b_input,
        "normalize": {"mode": config.normalize, "a": norm_a.as_dict(), "b": norm_b.as_dict()},
        "trim_to_equal": config.trim_to_equal,
        "trimmed": trimmed,
        "align": None if alignment is None else {"method": config.align, **alignment.as_dict()},
        "deviation": {"a_to_b": _stats(d_ab), "b_to_a": _stats(d_ba)},
        "config": asdict(config),
    }
    return CompareResult(
        summary=summary, a=a_pts, b=b_pts, d_ab=d_ab, d_ba=d_ba, signed_ab=signed, alignment=alignment, index_a=index_a
    )


def compare_files(
    path_a: str | os.PathLike[str],
    path_b: str | os.PathLike[str],
    config: CompareConfig | None = None,
    heatmap: str | os.PathLike[str] | None = None,
    on_step: Callable[[str], None] | None = None,
) -> CompareResult:
    """Load two clouds or meshes, compare them, and optionally write the deviation heatmap and histogram.

    Args:
        path_a: cloud or mesh under test.
        path_b: reference cloud or mesh.
        config: options.
        heatmap: output ``.ply`` of A coloured by its deviation to B; the histogram goes beside it
            as ``<stem>_histogram.png``.
        on_step: progress callback (see :func:`compare_clouds`).
    """
    from nerftwin.evaluate.geometry import load_geometry

    config = config or CompareConfig()
    config.validate()
    if heatmap is not None and Path(heatmap).suffix.lower() != ".ply":
        raise InputError(f"--heatmap must name a .ply file, got {heatmap}")
    step = on_step or (lambda _: None)
    step(f"loading {Path(path_a).name}")
    geo_a = load_geometry(path_a, config.samples, config.seed)
    step(f"loading {Path(path_b).name}")
    geo_b = load_geometry(path_b, config.samples, config.seed + 1)
    result = compare_clouds(
        geo_a.cloud.xyz,
        geo_b.cloud.xyz,
        config,
        b_normals=geo_b.cloud.normals,
        on_step=on_step,
        labels=(f"A ({path_a})", f"B ({path_b})"),
    )
    result.summary["inputs"] = {"a": geo_a.as_dict(), "b": geo_b.as_dict()}
    result.summary["heatmap"] = None
    result.summary["histogram"] = None
    if heatmap is not None:
        from nerftwin.evaluate.deviation import histogram_path, plot_deviation_histogram, write_heatmap

        step("writing the deviation heatmap")
        vmax = config.heatmap_max or float(np.percentile(result.d_ab, 99)) or config.fscore_tau
        write_heatmap(heatmap, result.a, result.d_ab, vmax, result.signed_ab)
        hist = plot_deviation_histogram(histogram_path(heatmap), result.d_ab, result.d_ba, config.fscore_tau, vmax)
        result.summary["heatmap"] = str(heatmap)
        result.summary["histogram"] = str(hist)
        result.summary["heatmap_max"] = vmax
    return result
