"""Time and peak memory of ``nerftwin export cloud`` for 1 M points (issue 7: < 60 s on 2 cores); prints JSON.

A synthetic tabletop of ``--size``² views (200² × 69 views: 60 training views hold 2.4 M pixels)
is trained for ``--steps`` steps on images shrunk ``--train-downscale`` times (training time is not
measured; the point is a realistic field), then ``nerftwin export cloud RUN --num-points 1000000``
runs in a fresh process, timed from the outside (wall and CPU, peak RSS of that process):

    {"points", "export_wall_s", "export_cpu_s", "peak_rss_mb", "threads", "load_avg"}

Usage:
    python benchmarks/export_speed.py --steps 600 --repeats 2 [--record]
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

from table import add_record_option, gigabytes, recorded, row_id, tick

GOAL_S = 60.0
ROWS = {"export_speed": {"size": 200, "views": 69, "steps": 300, "train_downscale": 2, "num_points": 1_000_000}}
"""Row id → the configuration it measured."""


def figure_text(result: dict) -> str:
    """The table's figure: points written, median wall time (each repeat's), CPU time, peak memory."""
    walls = result["export_wall_all_s"]
    each = f" median ({' / '.join(f'{w:.1f}' for w in walls)} s)" if len(walls) > 1 else ""
    wall = result["export_wall_s"]
    return (
        f"{result['points']:,} points; **{wall:.1f} s**{each}{tick(wall < GOAL_S)}, "
        f"{result['export_cpu_s']:.0f} s CPU, {gigabytes(result['peak_rss_mb'], 2)}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--size", type=int, default=200)
    parser.add_argument("--views", type=int, default=69)
    parser.add_argument("--steps", type=int, default=600, help="training steps before the export")
    parser.add_argument("--train-downscale", type=int, default=2)
    parser.add_argument("--num-points", type=int, default=1_000_000)
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--threads", type=int, default=2, help="torch threads of the export process (OMP_NUM_THREADS)")
    parser.add_argument("--train-threads", type=int, default=1, help="torch threads of the (untimed) training")
    parser.add_argument("--keep", help="keep data and run in this folder")
    add_record_option(parser)
    args = parser.parse_args()
    import torch

    torch.set_num_threads(args.train_threads)
    from nerftwin.field.registry import train_defaults
    from nerftwin.io.ply import read_ply
    from nerftwin.scene.dataset import load_dataset
    from nerftwin.synthetic import write_synthetic
    from nerftwin.train.trainer import TrainConfig, train

    with tempfile.TemporaryDirectory() as tmp:
        base = Path(args.keep or tmp)
        data, run = base / "data", base / "run"
        write_synthetic("tabletop", data, size=args.size, views=args.views, texture=True)
        config = TrainConfig(
            model="fast",
            background="auto",
            checkpoint_every=10**9,
            **{**train_defaults("fast"), "max_steps": args.steps, "downscale": args.train_downscale},
        )
        train(load_dataset(data), run, config, overwrite=True)
        nerftwin = Path(sys.executable).with_name("nerftwin")
        walls, cpus, peaks, points = [], [], [], 0
        env = {**os.environ, "OMP_NUM_THREADS": str(args.threads)}
        for r in range(args.repeats):
            out = base / f"cloud_{r}.ply"
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            start = time.perf_counter()
            subprocess.run(
                [str(nerftwin), "export", "cloud", str(run), "-o", str(out), "--num-points", str(args.num_points)],
                check=True,
                capture_output=True,
                env=env,
            )
            walls.append(time.perf_counter() - start)
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpus.append((after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime))
            peaks.append(after.ru_maxrss / 1024)  # the largest child so far
            points = len(read_ply(out).xyz)
        result = {
            "points": points,
            "num_points": args.num_points,
            "size": args.size,
            "train_steps": args.steps,
            "export_wall_s": round(statistics.median(walls), 1),
            "export_wall_all_s": [round(w, 1) for w in walls],
            "export_cpu_s": round(statistics.median(cpus), 1),
            "peak_rss_mb": round(max(peaks), 1),
            "threads": args.threads,
            "load_avg": round(os.getloadavg()[0], 1),
        }
        print(json.dumps(result))
    config = {key: getattr(args, key) for key in ROWS["export_speed"]}
    goal = f"{args.num_points / 1e6:g} M-point `export cloud` in < {GOAL_S:g} s"
    recorded(args, row_id("export_speed", config, ROWS), "`export_speed.py`", goal, figure_text(result))


if __name__ == "__main__":
    main()
