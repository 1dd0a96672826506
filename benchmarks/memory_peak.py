"""Peak memory (VmHWM of the command's own process) of `nerftwin isolate` on a 1 M-point cloud and of
`nerftwin frames` extracting 120 frames from a 1080p video; prints JSON. Goal (issue 13): < 2 GB each.

Each command runs in a fresh child process through the real CLI entry point (the wrapper of
``isolate_speed.py`` reports the child's peak resident memory on exit).

    python benchmarks/memory_peak.py [--points 1000000] [--seconds 20] [--fps 30] [--num-frames 120] [--video PATH]
        [--record]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from isolate_speed import _CLI_WRAPPER  # noqa: E402  (the child reports its peak RSS)
from table import add_record_option, recorded, row_id, source_options, tick  # noqa: E402

ROWS = {"memory_peak": {"points": 1_000_000, "video": None, "seconds": 20.0, "fps": 30.0, "num_frames": 120}}
"""Row id → the configuration it measured (``video``: the name of a given video; None: the generated one)."""
GOAL = "peak RSS of the CLI process < 2 GB"


def figure_text(result: dict) -> str:
    """The table's figure: each command's peak memory (and what it did); both under the bar?"""
    isolate, frames = result["isolate"], result["frames"]
    passed = max(isolate["peak_rss_mb"], frames["peak_rss_mb"]) < result["goal_peak_rss_mb"]
    return (
        f"`isolate` {isolate['n_points'] / 1e6:g} M points **{isolate['peak_rss_mb']:.0f} MB**; `frames` "
        f"{frames['num_frames']} of {frames['n_candidates']} frames of a {round(frames['duration_s'] or 0, 1):g} s "
        f"{frames['size'][1]}p video **{frames['peak_rss_mb']:.0f} MB**{tick(passed)}"
    )


def run_measured(args: list[str]) -> dict:
    """Run ``nerftwin ARGS`` in a child process; its wall time and peak resident memory."""
    cmd = [sys.executable, "-c", _CLI_WRAPPER.format(here=str(HERE)), *args]
    start = time.perf_counter()
    done = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, "COLUMNS": "120"})
    if done.returncode != 0:
        raise SystemExit(f"nerftwin {' '.join(args)} failed:\n{done.stderr[-2000:]}")
    return {
        "wall_s": round(time.perf_counter() - start, 1),
        "peak_rss_mb": round(float(done.stderr.rsplit("PEAK_RSS_MB", 1)[1].split()[0]), 1),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=1_000_000)
    parser.add_argument("--seconds", type=float, default=20.0, help="Length of the generated 1080p video.")
    parser.add_argument("--fps", type=float, default=30.0)
    parser.add_argument("--num-frames", type=int, default=120)
    parser.add_argument("--video", type=Path, default=None, help="Use this video instead of generating one.")
    add_record_option(parser)
    args = parser.parse_args()

    from frames_speed import make_video
    from nerftwin.capture.video import probe_video
    from nerftwin.io.ply import write_ply
    from nerftwin.synthetic.clouds import tabletop_cloud

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        cloud = tmp / "cloud.ply"
        write_ply(cloud, tabletop_cloud(n_points=args.points, seed=0).cloud)
        isolate = run_measured(["isolate", str(cloud), "-o", str(tmp / "objects")])
        n_objects = len(json.loads((tmp / "objects" / "summary.json").read_text())["objects"])
        video = args.video
        if video is None:
            video = Path(tempfile.gettempdir()) / f"nerftwin_bench_{int(args.seconds)}s_1080p_{int(args.fps)}fps.mp4"
            if not video.exists():
                make_video(video, args.seconds, args.fps)
        info = probe_video(video)
        frames = run_measured(
            ["frames", str(video), "-o", str(tmp / "data"), "--num-frames", str(args.num_frames), "--no-plot"]
        )
        n_candidates = json.loads((tmp / "data" / "frames.json").read_text())["n_candidates"]
    result = {
        "benchmark": "memory_peak",
        "isolate": {"n_points": args.points, "n_objects": n_objects, **isolate},
        "frames": {
            "video": str(video),
            "size": [info.width, info.height],
            "duration_s": info.duration_s,
            "num_frames": args.num_frames,
            "n_candidates": n_candidates,
            **frames,
        },
        "goal_peak_rss_mb": 2048,
        "load_average_1min": round(os.getloadavg()[0], 1),
    }
    print(json.dumps(result, indent=2))
    config = {
        "points": args.points,
        **source_options(args, "video", ("seconds", "fps")),
        "num_frames": args.num_frames,
    }
    recorded(args, row_id("memory_peak", config, ROWS), "`memory_peak.py`", GOAL, figure_text(result))


if __name__ == "__main__":
    main()
