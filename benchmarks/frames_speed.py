"""Benchmark: extract 120 frames from a 60 s 1080p video (goal: under 60 s on 2 CPU cores).

Generates the video once into /tmp (a panned noise texture at 30 fps, H.264; every 7th frame
blurred so the window selection has something to reject), then times ``extract_frames`` with the
defaults. Prints one JSON object.

    python benchmarks/frames_speed.py [--video PATH] [--seconds 60] [--fps 30] [--num-frames 120] [--record]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from table import add_record_option, recorded, row_id, source_options, tick

ROWS = {"frames_speed": {"video": None, "seconds": 60.0, "fps": 30.0, "num_frames": 120}}
"""Row id → the configuration it measured (``video``: the name of a given video; None: the generated one)."""


def goal_text(result: dict) -> str:
    """The table's goal: the frames asked for, the video, the bar."""
    height = result["size"][1]
    kind = "H.264 video" if result["generated"] else f"video (`{Path(result['video']).name}`)"
    return (
        f"{result['num_frames']} frames from a {round(result['duration_s'] or 0, 1):g} s {height}p "
        f"{round(result['fps'], 2):g} fps {kind} in < {result['goal_seconds']:g} s"
    )


def figure_text(result: dict) -> str:
    """The table's figure: wall and CPU seconds, against the bar."""
    return (
        f"{result['seconds']:.1f} s wall, {result['cpu_seconds']:.1f} s CPU"
        f"{tick(result['seconds'] < result['goal_seconds'])}"
    )


def make_video(path: Path, seconds: float, fps: float, width: int = 1920, height: int = 1080) -> None:
    """Write a textured, slowly panning test video (1080p H.264) to ``path``."""
    import cv2

    from nerftwin.io.video import write_video

    rng = np.random.default_rng(0)
    size = (width + 400, height + 200)
    shade = cv2.resize(rng.random((60, 100)).astype(np.float32), size, interpolation=cv2.INTER_CUBIC)
    fine = rng.random((height + 200, width + 400)).astype(np.float32)
    tint = cv2.resize(rng.uniform(0.4, 1.0, (6, 10, 3)).astype(np.float32), size, interpolation=cv2.INTER_CUBIC)
    grey = 0.93 * shade + 0.07 * fine  # channels share their structure, as in real footage
    base = (np.clip(grey[:, :, None] * tint, 0, 1) * 255).astype(np.uint8)

    def frames():
        for i in range(int(round(seconds * fps))):
            x = int(200 + 180 * np.sin(2 * np.pi * i / (10 * fps)))
            y = int(100 + 90 * np.cos(2 * np.pi * i / (15 * fps)))
            frame = base[y : y + height, x : x + width]
            yield cv2.GaussianBlur(frame, (0, 0), 2.5) if i % 7 == 3 else frame

    write_video(path, frames(), fps=fps, crf=23, preset="ultrafast")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--video", type=Path, default=None, help="Use this video instead of generating one.")
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--fps", type=float, default=30.0)
    parser.add_argument("--num-frames", type=int, default=120)
    add_record_option(parser)
    args = parser.parse_args()

    from nerftwin.capture.frames import FramesConfig, extract_frames
    from nerftwin.capture.video import probe_video

    video = args.video
    generate_s = None
    if video is None:
        video = Path(tempfile.gettempdir()) / f"nerftwin_bench_{int(args.seconds)}s_1080p_{int(args.fps)}fps.mp4"
        if not video.exists():
            start = time.perf_counter()
            make_video(video, args.seconds, args.fps)
            generate_s = time.perf_counter() - start
    info = probe_video(video)
    out = Path(tempfile.mkdtemp(prefix="nerftwin_bench_frames_"))
    try:
        start, cpu_start = time.perf_counter(), time.process_time()
        extracted = extract_frames(video, out, FramesConfig(num_frames=args.num_frames))
        elapsed, cpu = time.perf_counter() - start, time.process_time() - cpu_start
        reasons: dict[str, int] = {}
        for record in extracted.frames:
            if record["reason"]:
                reasons[record["reason"]] = reasons.get(record["reason"], 0) + 1
        picked_blurred = sum(1 for r in extracted.frames if r["video_frame"] % 7 == 3)
    finally:
        shutil.rmtree(out, ignore_errors=True)
    result = {
        "benchmark": "frames_speed",
        "video": str(video),
        "size": [info.width, info.height],
        "duration_s": info.duration_s,
        "fps": info.fps,
        "video_mb": round(os.path.getsize(video) / 1e6, 1),
        "video_mbit_s": round(os.path.getsize(video) * 8 / 1e6 / info.duration_s, 1) if info.duration_s else None,
        "num_frames": args.num_frames,
        "n_candidates": extracted.n_candidates,
        "n_kept": extracted.n_kept,
        "dropped": reasons,
        "candidates_that_are_blurred_frames": picked_blurred,
        "seconds": round(elapsed, 2),
        "cpu_seconds": round(cpu, 2),
        "load_average_1min": round(os.getloadavg()[0], 2),
        "goal_seconds": 60.0,
        "cpu_count": os.cpu_count(),
        "generate_video_s": None if generate_s is None else round(generate_s, 1),
        "generated": args.video is None,
    }
    print(json.dumps(result, indent=2))
    config = {**source_options(args, "video", ("seconds", "fps")), "num_frames": args.num_frames}
    recorded(args, row_id("frames_speed", config, ROWS), "`frames_speed.py`", goal_text(result), figure_text(result))


if __name__ == "__main__":
    main()
