"""Write the isolate stage's folder (DESIGN.md): ``object_NNN.ply``, ``summary.json``, ``hsv.png``,
``clusters.png``. Everything is computed before the first file is written, each file is written
atomically, stale ``object_NNN.ply`` of an earlier run are removed, and ``summary.json`` comes last,
so a folder with a summary is always a complete result."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from nerftwin.io.atomic import write_json_atomic
from nerftwin.io.ply import PointCloud, write_ply
from nerftwin.isolate.cluster import cluster_sizes, object_threshold
from nerftwin.isolate.figures import plot_clusters, plot_hsv_histograms
from nerftwin.isolate.pipeline import IsolateConfig, IsolateResult


def object_file(index: int) -> str:
    """File name of object ``index`` (``object_000.ply`` is the largest)."""
    return f"object_{index:03d}.ply"


def build_summary(cloud: PointCloud, result: IsolateResult, config: IsolateConfig, source: str = "") -> dict:
    """The ``summary.json`` document: DESIGN.md's keys, plus the input, counts and every setting.

    ``removed``: ``background`` backdrop-coloured points left out, ``noise`` every other point in no
    object (DBSCAN noise, fragments, unselected clusters), of which ``outliers`` were kept out of
    DBSCAN by the outlier test.
    """
    objects = []
    for k in range(result.n_objects):
        sel = result.objects == k
        xyz = cloud.xyz[sel].astype(np.float64)
        objects.append(
            {
                "file": object_file(k),
                "n_points": int(sel.sum()),
                "centroid": xyz.mean(axis=0).tolist(),
                "bbox_min": xyz.min(axis=0).tolist(),
                "bbox_max": xyz.max(axis=0).tolist(),
                "n_recovered": int((sel & result.recovered).sum()),
            }
        )
    sizes = cluster_sizes(result.clusters)
    return {
        "input": source,
        "n_points": len(cloud),
        "hsv": result.thresholds.to_json()
        | {
            "backdrop": result.backdrop_kind,
            "n_background": int(result.background.sum()),
            "n_shaded": int(result.shaded.sum()) if result.shaded is not None else 0,
        },
        "dbscan": {
            "eps": result.eps if result.eps is not None else config.eps,
            "eps_density": config.eps_density,
            "min_points": config.min_points,
            "voxel": config.voxel,
            "n_clusters": len(sizes),
        },
        "selection": {
            "objects": config.objects,
            "min_object_points": object_threshold(sizes, config.min_object_points),
        },
        "recover": {
            "tau": config.recover_radius if config.recover != "none" else None,
            "method": config.recover,
            "steps": config.recover_steps,
            "planes": [p.to_json() for p in result.planes],
            "n_recovered": int(result.recovered.sum()),
            "rejoin": config.rejoin,
            "rejoins": [join.to_json() for join in result.rejoins],
        },
        "objects": objects,
        "removed": result.counts() | {"outliers": int((result.outliers & (result.objects < 0)).sum())},
        "config": config.to_json(),
    }


def write_isolation(
    folder: str | os.PathLike[str], cloud: PointCloud, result: IsolateResult, config: IsolateConfig, source: str = ""
) -> dict:
    """Write one PLY per object (all of the input's properties kept), the pictures and the summary.

    Returns:
        The summary written to ``folder/summary.json``.
    """
    folder = Path(folder)
    summary = build_summary(cloud, result, config, source)
    parts = [cloud.subset(result.objects == k) for k in range(result.n_objects)]
    folder.mkdir(parents=True, exist_ok=True)
    stale_summary = folder / "summary.json"
    if stale_summary.exists():  # the folder is not a finished result until the new summary lands
        stale_summary.unlink()
    for k, part in enumerate(parts):
        write_ply(folder / object_file(k), part)
    keep = {object_file(k) for k in range(len(parts))}
    for old in folder.glob("object_[0-9][0-9][0-9].ply"):
        if old.name not in keep:
            old.unlink()
    plot_hsv_histograms(result.hsv, result.thresholds, folder / "hsv.png")
    plot_clusters(cloud.xyz, result.objects, result.background, folder / "clusters.png", seed=config.seed)
    write_json_atomic(folder / "summary.json", summary)
    return summary
