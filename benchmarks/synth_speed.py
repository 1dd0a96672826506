"""Time `nerftwin synth` (render + video + ground truth) for each scene; prints JSON.

Usage: python benchmarks/synth_speed.py [--size 96] [--views 40] [--repeats 3]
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--size", type=int, default=96)
    parser.add_argument("--views", type=int, default=40)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--scenes", default=",".join(SCENES))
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
    print(json.dumps({"benchmark": "synth_speed", "results": results, "peak_rss_mb": round(peak_mb, 1)}, indent=2))


if __name__ == "__main__":
    main()
