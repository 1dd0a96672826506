"""Time `compare` on 1 M vs 1 M points (synthetic furnished room vs the emptied room, 001's setting).

Prints JSON: wall-clock and CPU seconds (all threads; the honest figure on a shared machine) for the nearest-neighbour
part (Chamfer + F-score, both directions) and for each EMD approximation, with the values. Goals (issue 10, 2 cores):
Chamfer < 20 s, EMD approximation < 60 s.

Usage: python benchmarks/compare_speed.py [--points 1000000] [--methods grid,sliced] [--repeats 1] [--record]
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import time

import numpy as np

from nerftwin.evaluate.clouds import (
    NearestIndex,
    chamfer_from_distances,
    fscore_from_distances,
    normalization,
    trim_to_equal,
)
from nerftwin.evaluate.emd import earth_movers_distance
from nerftwin.synthetic import build_scene
from table import add_record_option, gigabytes, recorded, row_id, tick

ROWS = {"compare_speed": {"points": 1_000_000}}
"""Row id → the configuration it measured (the EMD methods timed are part of its figure)."""


def figure_text(result: dict) -> str:
    """The table's figure: the nearest-neighbour part's time, each EMD method's, peak memory; the bars met?"""
    emd = result["emd"]
    times = [
        f"EMD {e['method']} **{e['seconds']:.1f} s**" if k == 0 else f"{e['method']} {e['seconds']:.1f} s"
        for k, e in enumerate(emd)
    ]
    passed = result["chamfer_fscore_s"] < result["chamfer_goal_s"] and any(e["seconds"] < e["goal_s"] for e in emd)
    return (
        f"Chamfer + F **{result['chamfer_fscore_s']:.2f} s**, {', '.join(times)}, "
        f"{gigabytes(result['peak_rss_mb'], 2)}{tick(passed)}"
    )


def room_cloud(name: str, n: int, seed: int) -> np.ndarray:
    """``n`` area-uniform surface points of a synthetic room."""
    scene = build_scene(name)
    rng = np.random.default_rng(seed)
    xyz = scene.sample_surfaces(18_000.0 * n / 1_000_000, rng)["xyz"]
    while len(xyz) < n:
        xyz = np.concatenate([xyz, scene.sample_surfaces(18_000.0 * n / 1_000_000, rng)["xyz"]])
    return xyz[rng.choice(len(xyz), n, replace=False)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--points", type=int, default=1_000_000)
    parser.add_argument("--methods", default="grid,sliced", help="EMD methods to time (grid, sinkhorn, sliced)")
    parser.add_argument("--repeats", type=int, default=1)
    add_record_option(parser)
    args = parser.parse_args()

    a = room_cloud("room", args.points, 0)
    b = room_cloud("room_empty", args.points, 1)
    # 001's preprocessing: per-cloud unit normalisation, then equal sizes (already equal here).
    a, b = normalization(a, "unit").apply(a), normalization(b, "unit").apply(b)
    ka, kb = trim_to_equal(a, b)
    a, b = a[ka], b[kb]

    times, cpu, result = [], [], {}
    for _ in range(args.repeats):
        start, start_cpu = time.perf_counter(), time.process_time()
        d_ab = NearestIndex(b).query(a)[0]
        d_ba = NearestIndex(a).query(b)[0]
        cd = chamfer_from_distances(d_ab, d_ba)
        fs = fscore_from_distances(d_ab, d_ba, 0.01)
        times.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
        result = {"chamfer": cd.chamfer, "chamfer_squared": cd.chamfer_squared, "fscore": fs.as_dict()}
    out = {
        "benchmark": "compare_speed",
        "n_a": len(a),
        "n_b": len(b),
        "chamfer_fscore_s": round(statistics.median(times), 2),
        "chamfer_fscore_cpu_s": round(statistics.median(cpu), 2),
        "chamfer_goal_s": 20,
        **result,
        "emd": [],
    }
    for method in args.methods.split(","):
        times, cpu = [], []
        for _ in range(args.repeats):
            start, start_cpu = time.perf_counter(), time.process_time()
            emd = earth_movers_distance(a, b, method)
            times.append(time.perf_counter() - start)
            cpu.append(time.process_time() - start_cpu)
        out["emd"].append(
            {
                "method": method,
                "seconds": round(statistics.median(times), 2),
                "cpu_s": round(statistics.median(cpu), 2),
                "goal_s": 60,
                **emd.as_dict(),
            }
        )
    out["peak_rss_mb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
    print(json.dumps(out, indent=2))
    millions = f"{len(a) / 1e6:g} M"
    goal = f"{millions} vs {millions} points: Chamfer + F-score < {out['chamfer_goal_s']} s, EMD < 60 s"
    recorded(args, row_id("compare_speed", {"points": args.points}, ROWS), "`compare_speed.py`", goal, figure_text(out))


if __name__ == "__main__":
    main()
