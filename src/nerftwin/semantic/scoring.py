"""How well a removal did on a synthetic room, from its exact ground truth (tests and benchmarks).

A cloud point is labelled by what it depicts: nerftwin's exported points lie on the rays of
training pixels, so the view and pixel a point came from are found by projecting it into every
view (it lands on that pixel's centre, to float precision, in its own view only), and the point
takes the ground-truth label of that pixel (``gt/labels``). This scores the classification
independently of how accurate the field's depth is. ``truth_labels(..., method="nearest")``
instead takes the label of the nearest ground-truth surface sample (``gt/points.ply``) within
``tau`` (points farther from every surface count as floaters, label 0). Furniture = the scene's
non-architectural objects. The EMD and Chamfer distances to the emptied
room follow 001: each cloud normalised to the unit sphere, the larger trimmed to the size of the
smaller; the empty room is its exact surfaces (``gt/points_empty.ply``) or, as in 001, a cloud
reconstructed from a capture of the emptied room.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from nerftwin.errors import InputError


def _furniture_labels(gt: Path) -> list[int]:
    scene = json.loads((gt / "scene.json").read_text())
    return sorted(
        int(o["label"])
        for o in scene["objects"]
        if not o.get("architectural", False) and o["category"] not in ("backdrop", "marker")
    )


def pixel_labels(xyz: np.ndarray, data: str | os.PathLike[str], tolerance: float = 1e-3) -> np.ndarray:
    """(N,) ground-truth label of the training pixel each point was back-projected from (0: none found).

    Args:
        data: the synthetic data set (``transforms.json``, ``gt/labels``).
        tolerance: how close (pixels, on both axes) to a pixel centre a point must project.
    """
    import cv2

    from nerftwin.scene.dataset import load_dataset
    from nerftwin.scene.rays import project_points

    dataset = load_dataset(data)
    xyz = np.asarray(xyz, dtype=np.float64)
    label = np.zeros(len(xyz), dtype=np.int64)
    best = np.full(len(xyz), np.inf)
    for i in range(len(dataset)):
        image = cv2.imread(
            str(Path(data) / "gt" / "labels" / (Path(dataset.image_paths[i]).stem + ".png")), cv2.IMREAD_UNCHANGED
        )
        if image is None:
            raise InputError(f"no ground-truth label image for frame {i} in {Path(data) / 'gt' / 'labels'}")
        pixels, depth = project_points(dataset.cameras, i, xyz)
        offset = np.abs(pixels - (np.floor(pixels) + 0.5)).max(axis=1)
        h, w = image.shape[:2]
        inside = (depth > 0) & (pixels[:, 0] >= 0) & (pixels[:, 0] < w) & (pixels[:, 1] >= 0) & (pixels[:, 1] < h)
        hit = np.nonzero(inside & (offset < np.minimum(tolerance, best)))[0]
        best[hit] = offset[hit]
        label[hit] = image[pixels[hit, 1].astype(np.int64), pixels[hit, 0].astype(np.int64)]
    return label


def truth_labels(
    xyz: np.ndarray, data: str | os.PathLike[str], method: str = "pixel", tau: float = 0.05
) -> tuple[np.ndarray, np.ndarray]:
    """(N,) ground-truth label of each point (0: none) and (N,) True for furniture points.

    Args:
        data: the synthetic data set folder (with ``gt/``).
        method: "pixel" (the label of the pixel a point depicts) or "nearest" (nearest surface within ``tau``).
    """
    from scipy.spatial import cKDTree

    from nerftwin.io.ply import read_ply

    gt = Path(data) / "gt"
    if method == "pixel":
        label = pixel_labels(xyz, data)
    elif method == "nearest":
        points = read_ply(gt / "points.ply")
        if "label" not in points.extra:
            raise InputError(f"{gt / 'points.ply'} has no label property; is it a nerftwin synthetic ground truth?")
        dist, nearest = cKDTree(points.xyz).query(np.asarray(xyz, np.float64), workers=-1)
        label = np.where(dist <= tau, points.extra["label"][nearest].astype(np.int64), 0)
    else:
        raise InputError(f"method must be pixel or nearest, got {method!r}")
    return label, np.isin(label, _furniture_labels(gt))


def removal_scores(
    xyz: np.ndarray,
    removed: np.ndarray,
    data: str | os.PathLike[str],
    method: str = "pixel",
    emd: bool = True,
    empty: np.ndarray | None = None,
    labels: tuple[np.ndarray, np.ndarray] | None = None,
) -> dict[str, Any]:
    """Precision and recall of the removed furniture, share of architecture kept, EMD / Chamfer to the empty room
    (and ``emd_oracle``: the EMD with exactly the true furniture removed, the best a removal can do).

    Args:
        xyz: (N, 3) the uncleaned cloud (world frame). removed: (N,) bool.
        data: the synthetic data set folder. method: how points are labelled (``truth_labels``).
        empty: (M, 3) the empty room to measure against; None: its exact surfaces (``gt/points_empty.ply``).
            001 measures against a reconstruction of the physically emptied room, captured and
            reconstructed as the furnished one was (``synth room_empty`` with the same cameras).
        labels: ``truth_labels(xyz, data, method)`` when already computed (it projects every point
            into every view); None computes it.
    """
    from nerftwin.io.ply import read_ply

    removed = np.asarray(removed, bool)
    label, furniture = truth_labels(xyz, data, method) if labels is None else labels
    architecture = (label > 0) & ~furniture
    tp = int((removed & furniture).sum())
    out: dict[str, Any] = {
        "n_points": int(len(xyz)),
        "n_furniture": int(furniture.sum()),
        "n_architecture": int(architecture.sum()),
        "n_unlabelled": int((label == 0).sum()),
        "labels": method,
        "n_removed": int(removed.sum()),
        "precision": tp / max(int(removed.sum()), 1),
        "precision_of_labelled": tp / max(int((removed & (label > 0)).sum()), 1),
        "recall": tp / max(int(furniture.sum()), 1),
        "architecture_kept": float((~removed & architecture).sum() / max(int(architecture.sum()), 1)),
    }
    if emd:
        reference = read_ply(Path(data) / "gt" / "points_empty.ply").xyz if empty is None else empty
        out.update(distance_scores(xyz, removed, furniture, reference))
        out["emd_reference"] = "exact surfaces" if empty is None else "given cloud"
    return out


def distance_scores(xyz: np.ndarray, removed: np.ndarray, furniture: np.ndarray, empty: np.ndarray) -> dict[str, float]:
    """001's distances to the empty room for the filled cloud, the cleaned one and the oracle (true furniture removed).

    Args:
        xyz: (N, 3) the filled cloud. removed, furniture: (N,) bool. empty: (M, 3) the empty room.
    Returns:
        ``emd_filled``, ``emd_cleaned``, ``emd_drop`` (1 − cleaned / filled), ``chamfer_filled``,
        ``chamfer_cleaned``, ``emd_oracle``, ``emd_drop_oracle``: each cloud normalised to the unit
        sphere and the larger trimmed to the size of the smaller (001).
    """
    from nerftwin.evaluate.compare import CompareConfig, compare_clouds

    config = CompareConfig(normalize="unit", trim_to_equal=True, fscore_tau=0.01)
    xyz, empty = np.asarray(xyz, np.float64), np.asarray(empty, np.float64)
    before = compare_clouds(xyz, empty, config)
    after = compare_clouds(xyz[~np.asarray(removed, bool)], empty, config)
    oracle = compare_clouds(xyz[~np.asarray(furniture, bool)], empty, config)
    return {
        "emd_filled": before.summary["emd"],
        "emd_cleaned": after.summary["emd"],
        "emd_drop": 1.0 - after.summary["emd"] / before.summary["emd"],
        "chamfer_filled": before.summary["chamfer"],
        "chamfer_cleaned": after.summary["chamfer"],
        "emd_oracle": oracle.summary["emd"],
        "emd_drop_oracle": 1.0 - oracle.summary["emd"] / before.summary["emd"],
    }
