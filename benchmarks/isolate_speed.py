"""Time and peak memory of `nerftwin isolate` on a 1 M-point synthetic tabletop cloud; prints JSON.

The cloud (``nerftwin.synthetic.clouds.tabletop_cloud``: shading, noise, floaters, a green-striped
object) is written to a temporary PLY, then the real command runs in a child process, whose wall
time and peak resident memory (``ru_maxrss``) are reported, with the quality against ground truth.
Goal (issue 8): under 15 s and under 2 GB on 2 cores.

A second part clusters the raw cloud (no colour filter: every point, the worst case for memory)
with ``nerftwin.isolate.cluster.dbscan`` at 1 M points and with plain scikit-learn DBSCAN (the
reference, whose neighbourhoods grow as N × k) at ``--reference-points``, each in a fresh process.

Usage: python benchmarks/isolate_speed.py [--points 1000000] [--repeats 3] [--recover plane] [--reference-points 200000]
       [--record]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from table import add_record_option, recorded, row_id, tick

ROWS = {"isolate_speed": {"points": 1_000_000, "recover": "plane"}}
"""Row id → the configuration it measured (the seed and the DBSCAN part's size are not part of it)."""


def figure_text(result: dict) -> str:
    """The table's figure: median wall time (each repeat's), CPU time, peak memory, objects found and their worst
    precision and recall; the bars met?"""
    walls, goal = result["wall_s_all"], result["goal"]
    each = f" median ({' / '.join(f'{w:.2f}' for w in walls)} s)" if len(walls) > 1 else ""
    precision = int(1000 * min((o["precision"] for o in result["objects"]), default=0.0)) / 1000  # floored: "≥"
    recall = int(1000 * min((o["recall"] for o in result["objects"]), default=0.0)) / 1000
    found = len({o["truth"] for o in result["objects"]})
    passed = result["wall_s_median"] < goal["wall_s"] and result["peak_rss_mb"] < goal["peak_rss_mb"]
    return (
        f"**{result['wall_s_median']:.2f} s**{each}, {result['cpu_s_median']:.1f} s CPU, "
        f"**{result['peak_rss_mb']:.0f} MB**; {found}/{result['n_parts']} objects, "
        f"P ≥ {precision:.3f}, R {'= 1.0' if recall == 1.0 else f'≥ {recall:.3f}'}"
        f"{tick(passed and found == result['n_parts'] == result['n_objects'])}"
    )


def _peak_rss_mb() -> float:
    """This process's peak resident memory (VmHWM; unlike ru_maxrss it is not inherited through fork + exec)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


_CLI_WRAPPER = (
    "import atexit, sys; sys.path.insert(0, {here!r}); from isolate_speed import _peak_rss_mb; "
    "atexit.register(lambda: sys.stderr.write('\\nPEAK_RSS_MB %.1f\\n' % _peak_rss_mb())); "
    "sys.argv = ['nerftwin'] + sys.argv[1:]; from nerftwin.cli import main; main()"
)


def _cpu_children() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _dbscan_child(method: str, path: str) -> None:
    """Run in a child process: cluster a cloud's positions, print JSON time / peak memory."""
    from nerftwin.io.ply import read_ply
    from nerftwin.isolate.cluster import dbscan, dbscan_reference

    xyz = read_ply(path).xyz
    before = _peak_rss_mb()
    start = time.perf_counter()
    labels = (dbscan if method == "dbscan" else dbscan_reference)(xyz, 0.02, 10)
    seconds = time.perf_counter() - start
    after = _peak_rss_mb()
    print(
        json.dumps(
            {
                "method": method,
                "n_points": len(xyz),
                "seconds": round(seconds, 2),
                "peak_rss_mb": round(after, 1),
                "peak_rss_growth_mb": round(after - before, 1),
                "n_clusters": int(labels.max()) + 1,
            }
        )
    )


def _dbscan_part(method: str, path: Path) -> dict:
    cmd = [sys.executable, __file__, "--child", method, "--cloud", str(path)]
    return json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--reference-points", type=int, default=200_000)
    parser.add_argument("--child", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--cloud", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--points", type=int, default=1_000_000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--recover", default="plane")
    parser.add_argument("--seed", type=int, default=0)
    add_record_option(parser)
    args = parser.parse_args()
    if args.child:
        _dbscan_child(args.child, args.cloud)
        return

    from nerftwin.io.ply import read_ply, write_ply
    from nerftwin.synthetic.clouds import tabletop_cloud

    synthetic = tabletop_cloud(n_points=args.points, seed=args.seed)
    times, cpu, rss = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        cloud_path = Path(tmp) / "cloud.ply"
        write_ply(cloud_path, synthetic.cloud)
        for r in range(args.repeats):
            out = Path(tmp) / f"objects_{r}"
            wrapper = _CLI_WRAPPER.format(here=str(Path(__file__).resolve().parent))
            cmd = [sys.executable, "-c", wrapper, "isolate", str(cloud_path), "-o", str(out), "--recover", args.recover]
            start, cpu_start = time.perf_counter(), _cpu_children()
            done = subprocess.run(cmd, check=True, capture_output=True, text=True, env={**os.environ, "COLUMNS": "120"})
            times.append(time.perf_counter() - start)
            cpu.append(_cpu_children() - cpu_start)
            rss.append(float(done.stderr.rsplit("PEAK_RSS_MB", 1)[1].split()[0]))
        summary = json.loads((out / "summary.json").read_text())
        small_path = Path(tmp) / "small.ply"
        write_ply(small_path, tabletop_cloud(n_points=args.reference_points, seed=args.seed).cloud)
        raw = [
            _dbscan_part("dbscan", cloud_path),
            _dbscan_part("dbscan", small_path),
            _dbscan_part("reference", small_path),
        ]
        quality = []
        truth = synthetic.label
        # map each written object back to the ground truth through the point positions
        from scipy.spatial import cKDTree

        tree = cKDTree(synthetic.cloud.xyz)
        for item in summary["objects"]:
            part = read_ply(out / item["file"])
            idx = tree.query(part.xyz, k=1)[1]
            labels, counts = np.unique(truth[idx], return_counts=True)
            major = int(labels[np.argmax(counts)])
            tp = int((truth[idx] == major).sum())
            quality.append(
                {
                    "file": item["file"],
                    "truth": synthetic.name(major),
                    "n_points": item["n_points"],
                    "precision": round(tp / len(idx), 4),
                    "recall": round(tp / int((truth == major).sum()), 4),
                }
            )
    result = {
        "benchmark": "isolate_speed",
        "n_points": len(synthetic.cloud),
        "recover": args.recover,
        "cores": os.cpu_count(),
        "wall_s_median": round(statistics.median(times), 2),
        "wall_s_all": [round(t, 2) for t in times],
        "cpu_s_median": round(statistics.median(cpu), 2),
        "load_average_1min": round(os.getloadavg()[0], 1),
        "peak_rss_mb": round(max(rss), 1),
        "n_objects": len(summary["objects"]),
        "n_parts": len(synthetic.object_labels),
        "hsv": {k: summary["hsv"][k] for k in ("h", "s", "v", "auto")},
        "objects": quality,
        "raw_dbscan": raw,
        "goal": {"wall_s": 15, "peak_rss_mb": 2048},
    }
    print(json.dumps(result, indent=2))
    row = row_id("isolate_speed", {"points": args.points, "recover": args.recover}, ROWS)
    goal = f"`nerftwin isolate` on {args.points / 1e6:g} M points (synthetic tabletop): < 15 s, < 2 GB"
    recorded(args, row, "`isolate_speed.py`", goal, figure_text(result))


if __name__ == "__main__":
    main()
