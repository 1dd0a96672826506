"""``nerftwin demo``: film a synthetic tabletop, run the whole pipeline on the video, score it.

The capture is rendered by ``nerftwin.synthetic`` (green screen, several parts, one with a
backdrop-coloured stripe, an ArUco marker for metric scale), encoded as a video, and given to
``run_pipeline`` as a user's video would be: frames → COLMAP → training → isolation → meshes. The
estimated cameras are then aligned to the true ones (a similarity on the camera centres) and each
isolated object is scored against the ground-truth surface of the part it overlaps most.
"""

from __future__ import annotations

import dataclasses
import json
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from nerftwin.errors import InputError
from nerftwin.io.atomic import write_json_atomic
from nerftwin.pipeline.config import RunConfig
from nerftwin.pipeline.runner import RunReport, run_pipeline

DEMO_MARKER = 0.1
"""Edge in metres of the ArUco marker laid on the demo's table."""
DEMO_TAU = 0.005
"""F-score threshold in metres (5 mm)."""


DEMO_QUALITY = "standard"
"""The demo's budget (``pipeline.config.QUALITIES``): 1300 training steps, at most 300 s (measured:
2000 steps gave no better objects, see docs/benchmarks-history.md)."""


@dataclass
class DemoConfig:
    """Settings of ``nerftwin demo``."""

    size: int = 160
    """Width and height of the filmed frames in pixels."""
    views: int = 100
    """Frames of the synthetic video."""
    quality: str = DEMO_QUALITY
    """``run``'s budget by quality (draft, standard, best) for what is left at None below."""
    train_seconds: float | None = None
    """Longest training in seconds (None: the quality's, 300 s at standard: a slow or loaded machine
    still ends the demo within 10 minutes, with fewer steps; 0 = no limit)."""
    train_steps: int | None = None
    """Training steps (None: the quality's, 1300 at standard; 0: the model's default). A step budget
    makes the result the same on every machine; 1300 steps take about 150 s on a quiet 2-core machine."""
    tau: float = DEMO_TAU
    """F-score threshold (metres)."""
    seed: int = 0
    backdrop: str = "green"
    """The tabletop's backdrop colour (``synthetic.scenes.BACKDROPS``): green, white, grey or black."""


@dataclass
class ObjectScore:
    file: str
    """The isolated object's PLY (relative to the run folder)."""
    truth: str
    """Name of the ground-truth part it matched."""
    n_points: int
    fscore: float
    precision: float
    recall: float
    chamfer: float
    """Mean of the two mean nearest-neighbour distances (metres)."""


@dataclass
class DemoResult:
    out: Path
    n_true_objects: int
    objects: list[ObjectScore]
    psnr: float | None
    ssim: float | None
    camera_alignment_rmse: float
    """RMS distance of the aligned estimated camera centres from the true ones (metres)."""
    n_registered: int
    missing: list[str] = field(default_factory=list)
    """Ground-truth parts no isolated object matched."""
    seconds: dict[str, float] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        data = asdict(self)
        data["out"] = str(self.out)
        return data


def render_capture(out: Path, config: DemoConfig, on_view: Callable[[int, int], None] | None = None) -> Path:
    """Render the demo's synthetic tabletop and its video into ``out``; returns the video's path."""
    from nerftwin.synthetic import write_synthetic

    result = write_synthetic(
        "tabletop",
        out,
        size=config.size,
        views=config.views,
        video=True,
        texture=True,
        seed=config.seed,
        marker=DEMO_MARKER,
        backdrop=config.backdrop,
        on_view=on_view,
    )
    assert result.video is not None
    return result.video


def capture_complete(capture: Path) -> bool:
    """True when OUT/capture holds a whole rendered capture (the video is written last)."""
    return (capture / "video.mp4").is_file() and (capture / "gt" / "scene.json").is_file()


def camera_alignment(run: Path, capture: Path) -> tuple[np.ndarray, float, int]:
    """Similarity (4, 4) taking the run's world frame onto the capture's true frame, its RMSE, and #cameras.

    Estimated and true cameras are paired through frames.json's ``video_frame`` (the synthetic video
    shows view k as frame k).
    """
    from nerftwin.capture.pose_math import umeyama
    from nerftwin.io.transforms import read_transforms

    estimated = read_transforms(run / "transforms.json")
    truth = read_transforms(capture / "transforms.json")
    frames = {Path(f["file"]).name: f for f in json.loads((run / "frames.json").read_text())["frames"] if f.get("file")}
    pairs = []
    for k, path in enumerate(estimated.image_paths):
        frame = frames.get(Path(path).name)
        if (
            frame is not None
            and frame.get("video_frame") is not None
            and 0 <= int(frame["video_frame"]) < len(truth.cameras)
        ):
            pairs.append((k, int(frame["video_frame"])))
    if len(pairs) < 3:
        raise InputError(f"only {len(pairs)} estimated cameras could be paired with true ones; cannot align")
    est = estimated.cameras.centers[[p[0] for p in pairs]]
    true = truth.cameras.centers[[p[1] for p in pairs]]
    matrix = umeyama(est, true, with_scale=True)
    aligned = est @ matrix[:3, :3].T + matrix[:3, 3]
    rmse = float(np.sqrt(np.mean(np.sum((aligned - true) ** 2, axis=1))))
    return matrix, rmse, len(pairs)


def score_objects(run: Path, capture: Path, matrix: np.ndarray, tau: float) -> tuple[list[ObjectScore], list[str], int]:
    """Score each isolated object against the visible true surface of the part it overlaps most."""
    from nerftwin.evaluate.clouds import chamfer_from_distances, fscore_from_distances, nearest_distances
    from nerftwin.evaluate.visibility import visible_mask
    from nerftwin.io.ply import read_ply
    from nerftwin.io.transforms import read_transforms

    scene = json.loads((capture / "gt" / "scene.json").read_text())
    names = {k + 1: obj["name"] for k, obj in enumerate(scene["objects"])}
    foreground = [int(label) for label in scene["foreground_labels"]]
    gt = read_ply(capture / "gt" / "points.ply")
    labels = gt.extra["label"].astype(int)
    depth = np.load(capture / "gt" / "depth.npz")["depth"]
    cameras = read_transforms(capture / "transforms.json").cameras
    seen = visible_mask(gt.xyz, cameras, depth)
    truth = {label: gt.xyz[(labels == label) & seen].astype(np.float64) for label in foreground}
    fg_xyz = np.concatenate([truth[label] for label in foreground])
    fg_label = np.concatenate([np.full(len(truth[label]), label) for label in foreground])
    summary = json.loads((run / "objects" / "summary.json").read_text())
    scores, matched = [], set()
    for item in summary["objects"]:
        xyz = read_ply(run / "objects" / item["file"]).xyz.astype(np.float64)
        xyz = xyz @ matrix[:3, :3].T + matrix[:3, 3]
        _, nearest = nearest_distances(xyz, fg_xyz)
        label = int(np.bincount(fg_label[nearest]).argmax())
        d_ab, _ = nearest_distances(xyz, truth[label])
        d_ba, _ = nearest_distances(truth[label], xyz)
        f = fscore_from_distances(d_ab, d_ba, tau)
        c = chamfer_from_distances(d_ab, d_ba)
        matched.add(label)
        scores.append(
            ObjectScore(
                item["file"], names[label], len(xyz), float(f.f), float(f.precision), float(f.recall), float(c.chamfer)
            )
        )
    missing = [names[label] for label in foreground if label not in matched]
    return scores, missing, len(foreground)


def run_demo(
    out: str | os.PathLike[str],
    config: DemoConfig | None = None,
    on_capture: Callable[[int, int], None] | None = None,
    run_pipeline_fn: Callable[..., RunReport] | None = None,
) -> DemoResult:
    """Render the capture into OUT/capture, run the pipeline on its video into OUT, score, write OUT/demo.json.

    Args:
        run_pipeline_fn: ``run_pipeline`` itself, or a wrapper with progress display (the CLI's),
            called as fn(video, out, RunConfig, ...).
    """
    import time

    config = config or DemoConfig()
    out = Path(out)
    capture = out / "capture"
    runner = run_pipeline_fn or run_pipeline
    seconds: dict[str, float] = {}
    start = time.perf_counter()
    video = capture / "video.mp4"
    if not capture_complete(capture):
        video = render_capture(capture, config, on_capture)
    seconds["capture"] = time.perf_counter() - start
    run_config = RunConfig(
        preset="tabletop",
        num_frames=config.views,
        max_size=config.size,
        marker_size=DEMO_MARKER,
        quality=config.quality,
        train_seconds=config.train_seconds,
        train_steps=config.train_steps,
        seed=config.seed,
        report=False,
    )
    start = time.perf_counter()
    report = runner(video, out, run_config)
    seconds["pipeline"] = time.perf_counter() - start
    start = time.perf_counter()
    matrix, rmse, n_pairs = camera_alignment(out, capture)
    scores, missing, n_true = score_objects(out, capture, matrix, config.tau)
    evaluation = report.summary("eval")
    seconds["scoring"] = time.perf_counter() - start
    result = DemoResult(
        out=out,
        n_true_objects=n_true,
        objects=scores,
        psnr=evaluation.get("psnr"),
        ssim=evaluation.get("ssim"),
        camera_alignment_rmse=rmse,
        n_registered=n_pairs,
        missing=missing,
        seconds={k: round(v, 1) for k, v in seconds.items()},
    )
    write_json_atomic(out / "demo.json", {"tau": config.tau, **result.to_json()})
    runner(video, out, dataclasses.replace(run_config, report=True))  # only the report stage runs: the rest is complete
    return result
