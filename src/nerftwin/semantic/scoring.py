"""How well a removal did on a synthetic room, from its exact ground truth (tests and benchmarks).

Each cloud point takes the label of the nearest ground-truth surface sample (``gt/points.ply``)
within ``tau``; points farther than that from every surface (floaters) are counted apart.
Furniture = the scene's non-architectural objects. The EMD and Chamfer distances to the emptied
room (``gt/points_empty.ply``) follow 001: each cloud normalised to the unit sphere, the larger
trimmed to the size of the smaller.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from nerftwin.errors import InputError


def truth_labels(xyz: np.ndarray, gt: str | os.PathLike[str], tau: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """(N,) ground-truth label of each point (0 beyond ``tau``) and (N,) True for furniture points.

    Args:
        gt: the synthetic data set's ``gt`` folder.
    """
    from scipy.spatial import cKDTree

    from nerftwin.io.ply import read_ply

    gt = Path(gt)
    points = read_ply(gt / "points.ply")
    if "label" not in points.extra:
        raise InputError(f"{gt / 'points.ply'} has no label property; is it a nerftwin synthetic ground truth?")
    scene = json.loads((gt / "scene.json").read_text())
    furniture = {int(o["label"]) for o in scene["objects"] if not o.get("architectural", False) and o["category"] not in ("backdrop", "marker")}
    dist, nearest = cKDTree(points.xyz).query(np.asarray(xyz, np.float64), workers=-1)
    label = np.where(dist <= tau, points.extra["label"][nearest].astype(np.int64), 0)
    return label, np.isin(label, sorted(furniture))


def removal_scores(xyz: np.ndarray, removed: np.ndarray, gt: str | os.PathLike[str], tau: float = 0.05, emd: bool = True) -> dict[str, Any]:
    """Precision and recall of the removed furniture, share of architecture kept, EMD / Chamfer to the empty room.

    Args:
        xyz: (N, 3) the uncleaned cloud (world frame). removed: (N,) bool.
    """
    from nerftwin.evaluate.compare import CompareConfig, compare_clouds
    from nerftwin.io.ply import read_ply

    removed = np.asarray(removed, bool)
    label, furniture = truth_labels(xyz, gt, tau)
    architecture = (label > 0) & ~furniture
    tp = int((removed & furniture).sum())
    out: dict[str, Any] = {
        "n_points": int(len(xyz)), "n_furniture": int(furniture.sum()), "n_architecture": int(architecture.sum()),
        "n_floaters": int((label == 0).sum()), "n_removed": int(removed.sum()),
        "precision": tp / max(int(removed.sum()), 1),
        "precision_of_labelled": tp / max(int((removed & (label > 0)).sum()), 1),
        "recall": tp / max(int(furniture.sum()), 1),
        "architecture_kept": float((~removed & architecture).sum() / max(int(architecture.sum()), 1)),
        "floaters_removed": float((removed & (label == 0)).sum() / max(int((label == 0).sum()), 1)),
    }
    if emd:
        empty = read_ply(Path(gt) / "points_empty.ply").xyz
        config = CompareConfig(normalize="unit", trim_to_equal=True, fscore_tau=0.01)
        before = compare_clouds(np.asarray(xyz, np.float64), empty, config)
        after = compare_clouds(np.asarray(xyz, np.float64)[~removed], empty, config)
        out.update({
            "emd_filled": before.summary["emd"], "emd_cleaned": after.summary["emd"], "emd_drop": 1.0 - after.summary["emd"] / before.summary["emd"],
            "chamfer_filled": before.summary["chamfer"], "chamfer_cleaned": after.summary["chamfer"],
        })
    return out
