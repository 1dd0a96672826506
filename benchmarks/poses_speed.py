"""Benchmark: pose 100 video frames at 640×480 with COLMAP (goal: under 5 minutes on 2 CPU cores).

Renders the textured synthetic tabletop orbit once into /tmp (100 views, 640×480, with a
frames.json so it is treated as a video: sequential matching with loop detection), then times
``pose_with_sfm`` with the defaults on a fresh copy and measures the poses against the exact
ground truth after a similarity alignment. Prints one JSON object.

    python benchmarks/poses_speed.py [--data DIR] [--views 100] [--width 640] [--height 480] [--matcher auto]
        [--marker 0.08]

With ``--marker SIZE`` the floor carries an ArUco marker of that edge (metres) and the metric
scale it gives (``nerftwin scale --marker-size``) is measured against the truth too.
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from table import recorded


def _cameras(views: int, width: int, height: int):
    from nerftwin.cameras import Cameras
    from nerftwin.synthetic import camera_path

    square = camera_path("tabletop", views, width)
    return Cameras(square.c2w, square.fx, square.fy, width / 2.0, height / 2.0, width, height)


def _render(args: tuple[str, int, int, int, float | None, int]) -> None:
    from nerftwin.io.images import write_image
    from nerftwin.synthetic import build_scene

    root, views, width, height, marker, i = args
    scene = build_scene("tabletop", texture=True, marker=marker)
    result = scene.render(_cameras(views, width, height), i, supersample=1)
    write_image(Path(root) / "images" / f"frame_{i:05d}.png", result["rgb"])


def make_capture(
    root: Path, views: int, width: int, height: int, marker: float | None = None, workers: int = 2
) -> None:
    """Render the capture (images, frames.json, ground-truth transforms) into ``root``."""
    from nerftwin.io.atomic import write_json_atomic
    from nerftwin.io.transforms import write_transforms

    (root / "images").mkdir(parents=True, exist_ok=True)
    with ProcessPoolExecutor(workers) as pool:
        list(pool.map(_render, [(str(root), views, width, height, marker, i) for i in range(views)]))
    names = [f"images/frame_{i:05d}.png" for i in range(views)]
    write_transforms(root / "gt_transforms.json", _cameras(views, width, height), names, extra={"metric": True})
    frames = [
        {
            "file": n,
            "source": "synthetic.mp4",
            "video_frame": i,
            "time_s": i / 24.0,
            "sharpness": None,
            "misalignment": None,
            "exposure": None,
            "kept": True,
        }
        for i, n in enumerate(names)
    ]
    write_json_atomic(root / "frames.json", {"source": "synthetic.mp4", "frames": frames})


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--data", type=Path, default=None, help="Capture folder (rendered there when it does not exist)."
    )
    parser.add_argument("--views", type=int, default=100)
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--matcher", default="auto")
    parser.add_argument("--max-features", type=int, default=8192)
    parser.add_argument(
        "--marker",
        type=float,
        default=None,
        help="Edge in metres of an ArUco marker on the floor (measures the metric scale).",
    )
    parser.add_argument("--record", action="store_true", help="replace this configuration's row of the table")
    args = parser.parse_args()

    from nerftwin.capture.pose_folder import pose_with_sfm
    from nerftwin.capture.pose_math import pose_errors
    from nerftwin.capture.sfm import SfmConfig
    from nerftwin.io.transforms import read_transforms

    suffix = f"_marker{args.marker:g}" if args.marker else ""
    data = (
        args.data
        or Path(tempfile.gettempdir()) / f"nerftwin_bench_poses_{args.views}_{args.width}x{args.height}{suffix}"
    )
    render_s = None
    if not (data / "gt_transforms.json").is_file():
        start = time.perf_counter()
        make_capture(data, args.views, args.width, args.height, args.marker)
        render_s = time.perf_counter() - start
    work = Path(tempfile.mkdtemp(prefix="nerftwin_bench_poses_"))
    try:
        shutil.copytree(data / "images", work / "images")
        shutil.copy(data / "frames.json", work / "frames.json")
        start = time.perf_counter()
        report = pose_with_sfm(work, SfmConfig(matcher=args.matcher, max_features=args.max_features))
        elapsed = time.perf_counter() - start
        est = read_transforms(work / "transforms.json")
        gt = read_transforms(data / "gt_transforms.json")
        gt_index = {p.name: i for i, p in enumerate(gt.image_paths)}
        errors = pose_errors(est.cameras.c2w, gt.cameras.c2w[[gt_index[p.name] for p in est.image_paths]])
        marker = None
        if args.marker:
            from nerftwin.capture.marker import marker_scale
            from nerftwin.io.images import read_image

            start = time.perf_counter()
            found = marker_scale(est.cameras, (read_image(p) for p in est.image_paths), args.marker)
            # after scaling by found.factor, the similarity to the truth has scale errors.scale / factor
            marker = {
                "views": len(found.views),
                "factor": found.factor,
                "metric_error_rel": errors.scale / found.factor - 1.0,
                "edge_spread": found.edge_spread,
                "reprojection_error_px": found.reprojection_error_px,
                "seconds": round(time.perf_counter() - start, 2),
            }
    finally:
        shutil.rmtree(work, ignore_errors=True)
    assert report.sfm is not None
    goal_s = 60 if args.width * args.height <= 320 * 240 else 300  # issue 24: 320×240 in a minute
    result = {
        "benchmark": "poses_speed",
        "views": args.views,
        "size": [args.width, args.height],
        "matcher": report.sfm.matcher,
        "max_features": args.max_features,
        "median_features": report.sfm.median_features,
        "render_s": render_s,
        "pose_s": round(elapsed, 2),
        "steps_s": {k: round(v, 2) for k, v in report.sfm.timings.items()},
        "registered": report.n_registered,
        "registered_fraction": report.registered_fraction,
        "model_sizes": report.sfm.model_sizes,
        "goal_s": goal_s,
        "passed": bool(elapsed < goal_s and report.registered_fraction >= 0.95),
        **{k: round(v, 5) for k, v in errors.summary().items()},
        "focal_error_rel": float(np.median(est.cameras.fx) / gt.cameras.fx[0] - 1.0),
        "marker": marker,
    }
    print(json.dumps(result, indent=2))
    steps = ", ".join(f"{k} {v:.1f}" for k, v in result["steps_s"].items())
    figure = (
        f"**{result['pose_s']:.1f} s** ({steps} s); {result['registered']}/{args.views} registered; median rotation "
        f"{result['median_rotation_deg']:.2f}° (max {result['max_rotation_deg']:.2f}°), centre "
        f"{100 * result['median_centre_error_rel']:.2f} % of radius"
        + (f"; marker scale {100 * marker['metric_error_rel']:+.2f} % ({marker['views']} views)" if marker else "")
        + (" ✓" if result["passed"] else " ✗")
    )
    row = "poses_speed-marker" if args.marker else f"poses_speed-{args.width}x{args.height}"
    goal = f"SfM of {args.views} frames {args.width}×{args.height} (synthetic tabletop), verification included"
    goal += f", < {goal_s} s"
    recorded(args, row, "`poses_speed.py`", goal, figure)


if __name__ == "__main__":
    main()
