"""Time sampling a trained field's density on a 256³ grid (``nerftwin export grid`` / ``plan contact``); prints JSON.

Trains the fast model on the synthetic ``object`` scene for ``--train-seconds`` (or uses ``--run``), then
samples the density over the scene box at ``--resolution`` and runs the contact planner on it.

Usage: python benchmarks/grid_speed.py [--resolution 256] [--train-seconds 60] [--run RUN] [--record]
"""

from __future__ import annotations

import argparse
import json
import resource
import tempfile
import time
from pathlib import Path

import numpy as np

from table import add_record_option, gigabytes, recorded, row_id, source_options

ROWS = {"grid_speed": {"resolution": 256, "train_seconds": 60.0, "run": None}}
"""Row id → the configuration it measured (``run``: the name of a given run folder; None: one trained here)."""


def figure_text(result: dict) -> str:
    """The table's figure: grid points and sampling time, the contact plan's axis error, peak memory."""
    return (
        f"{result['points'] / 1e6:.1f} M points in **{result['sample_s']:.2f} s**; "
        f"axis error **{result['plan_axis_error_deg']:.3f}°**; {gigabytes(result['peak_rss_mb'], 2)}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--resolution", type=int, default=256)
    parser.add_argument("--train-seconds", type=float, default=60.0)
    parser.add_argument("--run", help="an existing run folder instead of training one")
    add_record_option(parser)
    args = parser.parse_args()
    from nerftwin.export.grid import GridConfig, sample_grid
    from nerftwin.plan.trajectory import ContactConfig, plan_contact
    from nerftwin.synthetic.scenes import OBJECT_AXIS
    from nerftwin.train.checkpoint import load_checkpoint

    with tempfile.TemporaryDirectory() as tmp:
        run = args.run
        if run is None:
            from nerftwin.field.registry import train_defaults
            from nerftwin.scene.dataset import load_dataset
            from nerftwin.synthetic import write_synthetic
            from nerftwin.train.trainer import TrainConfig, train

            write_synthetic("object", Path(tmp) / "data", size=100, views=69, texture=True)
            run = str(Path(tmp) / "run")
            train(
                load_dataset(Path(tmp) / "data"),
                run,
                TrainConfig(
                    model="fast", max_seconds=args.train_seconds, **{**train_defaults("fast"), "max_steps": 10**9}
                ),
            )
        ckpt = load_checkpoint(run)
        box = ckpt.frame.scene_box_world
        start = time.perf_counter()
        grid = sample_grid(ckpt.density_world, box[0], box[1], GridConfig(resolution=args.resolution))
        seconds = time.perf_counter() - start
        plan = plan_contact(grid, ContactConfig(threshold=10.0, step=0.5), force=True)
        angle = float(np.degrees(np.arccos(min(1.0, abs(float(np.dot(plan["direction"], OBJECT_AXIS)))))))
    result = {
        "benchmark": "grid_speed",
        "model": ckpt.model_name,
        "resolution": list(grid.density.shape),
        "points": int(grid.density.size),
        "sample_s": round(seconds, 2),
        "points_per_s": round(grid.density.size / seconds),
        "plan_n_points": plan["n_points"],
        "plan_axis_error_deg": round(angle, 3),
        "plan_variance": round(plan["variance"], 5),
        "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
    }
    print(json.dumps(result, indent=2))
    config = {"resolution": args.resolution, **source_options(args, "run", ("train_seconds",))}
    goal = f"density on a {args.resolution}³ grid; contact plan's axis"
    recorded(args, row_id("grid_speed", config, ROWS), "`grid_speed.py`", goal, figure_text(result))


if __name__ == "__main__":
    main()
