"""Time `nerftwin synth` (render + video + ground truth) for each scene; prints JSON.

Usage: python benchmarks/synth_speed.py [--size 96] [--views 40] [--repeats 3] [--scenes tabletop,room] [--record]
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import tempfile
import time

from nerftwin.io.video import count_video_frames
from nerftwin.synthetic import SCENES, write_synthetic
from table import add_record_option, recorded, row_id

ROWS = {"synth_speed": {"size": 96, "views": 40, "scenes": tuple(sorted(SCENES))}}
"""Row id → the configuration it measured."""


def figure_text(result: dict) -> str:
    """The table's figure: each scene's median seconds."""
    return ", ".join(f"{r['scene']} {r['median_s']:.1f} s" for r in result["results"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--size", type=int, default=96)
    parser.add_argument("--views", type=int, default=40)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--scenes", default=",".join(SCENES))
    add_record_option(parser)
    args = parser.parse_args()
    results = []
    for scene in args.scenes.split(","):
        times = []
        for _ in range(args.repeats):
            with tempfile.TemporaryDirectory() as tmp:
                start = time.perf_counter()
                result = write_synthetic(scene, tmp, size=args.size, views=args.views, video=True, texture=True)
                times.append(time.perf_counter() - start)
                frames = count_video_frames(result.video)
        results.append(
            {
                "scene": scene,
                "size": args.size,
                "views": args.views,
                "median_s": round(statistics.median(times), 2),
                "video_frames": frames,
                "gt_points": result.n_gt_points,
            }
        )
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    result = {"benchmark": "synth_speed", "results": results, "peak_rss_mb": round(peak_mb, 1)}
    print(json.dumps(result, indent=2))
    scenes = tuple(sorted(args.scenes.split(",")))
    row = row_id("synth_speed", {"size": args.size, "views": args.views, "scenes": scenes}, ROWS)
    goal = f"render + video + ground truth, {args.size} px × {args.views} views"
    recorded(args, row, "`synth_speed.py`", goal, figure_text(result))


if __name__ == "__main__":
    main()
