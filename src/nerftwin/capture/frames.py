"""The frames stage: a video (or a folder of photos) → the frames worth reconstructing from.

Candidates are the sharpest frame of each of ``num_frames`` windows spread over the video; each is
measured (sharpness, colour misalignment, exposure) and dropped with a ``reason`` when it is
misaligned, badly exposed or blurry relative to its neighbours. Kept frames are written as
``DATA/images/frame_NNNNN.png`` (numbered in time order) and every candidate is listed in
``DATA/frames.json``::

    {"source": ..., "frames": [{"file", "source", "video_frame", "time_s", "sharpness",
                                "misalignment", "exposure", "kept", "reason"}, ...], ...}

``file`` is null for dropped candidates. Nothing is left half-written: frames are staged in a
hidden folder inside DATA and moved into ``images/`` only when at least one frame is kept, and
``frames.json`` is written last, atomically.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from nerftwin.errors import DatasetError, InputError
from nerftwin.io.atomic import write_json_atomic
from nerftwin.io.images import IMAGE_SUFFIXES, write_image

FRAME_PATTERN = "frame_{:05d}.png"
WORKERS = 2
"""Threads that measure and write candidates while the video decodes."""
REASONS = ("overexposed", "underexposed", "blurry", "misaligned")
UNREADABLE = "unreadable"
"""``reason`` of a photo that could not be read (skipped, listed in frames.json)."""
MIN_READABLE_PHOTOS = 3
"""A photo folder with fewer readable photos than this is an error."""
"""Reasons this stage gives, in the order they are checked (the first that applies is reported):
clipping is unambiguous; a blurred frame has too little edge structure for its misalignment to be
measured reliably, so blur is reported before misalignment."""


@dataclass
class FramesConfig:
    """Options of ``nerftwin frames``."""

    num_frames: int = 120
    """Number of windows spread evenly over the video (one candidate each; 000 uses ~120); 0 = every frame."""
    max_size: int = 1600
    """Longest side of the written frames in pixels (downscaled with area filtering; never upscaled); 0 = keep."""
    drop_blurry: bool = True
    """Drop candidates whose sharpness is below ``blur_ratio`` × the median of their neighbours."""
    drop_misaligned: bool = True
    """Drop candidates whose colour channels are displaced by more than ``max_misalignment`` pixels (004)."""
    drop_exposure: bool = True
    """Drop candidates with more than ``max_clipped`` of their subject's pixels clipped to black or white (a
    uniform black or white backdrop connected to the frame's border is not the subject; see ``quality``)."""
    sharpness_window: int | None = None
    """Compare only this many frames nearest each window's centre; None = every frame of the window."""
    blur_ratio: float = 0.4
    """A candidate is blurry when its sharpness is below this fraction of the reference median."""
    blur_context: int = 15
    """Candidates in the running median a candidate is compared to (centred); 0 = all candidates of the video."""
    max_misalignment: float = 1.5
    """Largest colour-channel displacement in pixels (of the source frame) that is still kept."""
    max_clipped: float = 0.5
    """Largest fraction of the subject's pixels clipped (grey ≤ ``clip_low`` or ≥ ``clip_high``) still kept."""
    clip_low: float = 5.0
    """Grey level (0–255) at or below which a pixel counts as under-exposed."""
    clip_high: float = 250.0
    """Grey level (0–255) at or above which a pixel counts as over-exposed."""
    plot: bool = True
    """Also draw DATA/frames.png (sharpness and misalignment of every candidate)."""

    def validate(self) -> None:
        """Raise InputError on out-of-range options."""
        if self.num_frames < 0:
            raise InputError(f"--num-frames must be 0 (every frame) or positive, got {self.num_frames}")
        if self.max_size < 0 or 0 < self.max_size < 16:
            raise InputError(f"--max-size must be 0 (keep the size) or at least 16 pixels, got {self.max_size}")
        if self.sharpness_window is not None and self.sharpness_window < 1:
            raise InputError(f"--sharpness-window must be at least 1 frame, got {self.sharpness_window}")
        if not 0.0 < self.blur_ratio < 1.0:
            raise InputError(f"--blur-ratio must be in (0, 1), got {self.blur_ratio}")
        if self.blur_context < 0:
            raise InputError(f"--blur-context must be 0 (whole video) or positive, got {self.blur_context}")
        if self.max_misalignment <= 0:
            raise InputError(f"--max-misalignment must be positive (pixels), got {self.max_misalignment}")
        if not 0.0 < self.max_clipped <= 1.0:
            raise InputError(f"--max-clipped must be in (0, 1], got {self.max_clipped}")
        if not 0 <= self.clip_low < self.clip_high <= 255:
            raise InputError(
                f"clip levels must satisfy 0 <= clip_low < clip_high <= 255, got {self.clip_low}, {self.clip_high}"
            )


@dataclass
class FramesResult:
    """What the frames stage wrote."""

    root: Path
    frames_json: Path
    frames: list[dict[str, Any]]
    n_candidates: int
    n_kept: int
    warnings: list[str] = field(default_factory=list)
    reference: np.ndarray | None = None
    """(N,) median sharpness each candidate was compared to."""
    plot: Path | None = None


def reference_sharpness(values: np.ndarray, context: int) -> np.ndarray:
    """Median sharpness each candidate is compared to.

    Args:
        values: (N,) sharpness of the candidates in time order.
        context: size of the centred running window (clipped at the ends, so every median uses
            ``min(context, N)`` candidates); 0 = the median of all candidates.

    Returns:
        (N,) float64 medians.
    """
    values = np.asarray(values, dtype=np.float64)
    n = len(values)
    if n == 0:
        return values.copy()
    if context <= 0 or context >= n:
        return np.full(n, np.median(values))
    out = np.empty(n)
    for i in range(n):
        lo = min(max(0, i - context // 2), n - context)
        out[i] = np.median(values[lo : lo + context])
    return out


def decide(records: list[dict[str, Any]], under: np.ndarray, over: np.ndarray, config: FramesConfig) -> np.ndarray:
    """Fill ``kept`` and ``reason`` of each candidate record in place; return the sharpness references.

    The checks run in the order of ``REASONS``; the first that applies (and is enabled) is the
    reason. The sharpness references are medians over all candidates, dropped or not.

    Args:
        records: candidate records with ``sharpness``, ``misalignment`` and ``exposure``.
        under, over: (N,) under- and over-exposed fractions of each candidate.

    Returns:
        (N,) the median sharpness each candidate was compared to (:func:`reference_sharpness`).
    """
    sharp = np.array([r["sharpness"] for r in records], dtype=np.float64)
    reference = reference_sharpness(sharp, config.blur_context)
    for i, record in enumerate(records):
        reasons = []
        if config.drop_exposure and record["exposure"] > config.max_clipped:
            reasons.append("overexposed" if over[i] >= under[i] else "underexposed")
        if config.drop_blurry and sharp[i] < config.blur_ratio * reference[i]:
            reasons.append("blurry")
        if (
            config.drop_misaligned
            and record["misalignment"] is not None
            and record["misalignment"] > config.max_misalignment
        ):
            reasons.append("misaligned")
        record["kept"] = not reasons
        record["reason"] = reasons[0] if reasons else None
    return reference


def resize_max(image: np.ndarray, max_size: int) -> np.ndarray:
    """Downscale (area filter) so the longer side is at most ``max_size``; 0 or a smaller image: unchanged."""
    import cv2

    h, w = image.shape[:2]
    if max_size <= 0 or max(h, w) <= max_size:
        return image
    scale = max_size / max(h, w)
    return cv2.resize(image, (max(1, round(w * scale)), max(1, round(h * scale))), interpolation=cv2.INTER_AREA)


def measure_candidate(image: np.ndarray, clip_low: float = 5.0, clip_high: float = 250.0) -> dict[str, float]:
    """Sharpness, colour misalignment and exposure of one candidate.

    Args:
        image: (H, W, 3) RGB or (H, W, 4) RGBA uint8; with alpha, exposure counts opaque pixels only.

    Returns:
        ``sharpness``, ``misalignment`` (pixels, NaN when not measurable), ``exposure`` (clipped
        fraction of the subject, a black or white backdrop left out:
        :func:`~nerftwin.capture.quality.subject_clipped_fractions`), ``under`` and ``over`` (its two parts).
    """
    from nerftwin.capture.quality import misalignment, sharpness, subject_clipped_fractions, to_gray

    rgb = image[:, :, :3]
    gray = to_gray(rgb)
    opaque = image[:, :, 3] >= 128 if image.shape[2] == 4 else None
    valid = opaque if opaque is not None and opaque.any() else None
    under, over, _ = subject_clipped_fractions(gray, clip_low, clip_high, valid)
    return {
        "sharpness": sharpness(gray),
        "misalignment": misalignment(rgb),
        "exposure": under + over,
        "under": under,
        "over": over,
    }


def _stage_candidate(image: np.ndarray, path: Path, config: FramesConfig) -> dict[str, float]:
    """Measure a candidate and write its resized copy to ``path`` (runs in a worker thread)."""
    values = measure_candidate(image, config.clip_low, config.clip_high)
    write_image(path, resize_max(image, config.max_size))
    return values


def _check_output(out: Path, source: Path) -> None:
    """Refuse outputs that would destroy inputs or other people's images."""
    images = out / "images"
    if out.exists() and not out.is_dir():
        raise InputError(f"output {out} exists and is not a folder; pass a folder with -o")
    if source.is_dir() and os.path.realpath(source) in (os.path.realpath(images), os.path.realpath(out)):
        raise InputError(
            f"the photo folder {source} is the output's images folder; choose another output folder with -o"
        )
    if images.is_dir():
        foreign = [p.name for p in images.iterdir() if not _is_frame_name(p.name)]
        if foreign:
            raise InputError(
                f"{images} already holds files nerftwin did not write ({foreign[0]}, ...); "
                "choose an empty output folder"
            )


def _is_frame_name(name: str) -> bool:
    return name.startswith("frame_") and name.endswith(".png") and name[6:-4].isdigit()


def extract_frames(
    source: str | os.PathLike[str],
    out: str | os.PathLike[str],
    config: FramesConfig | None = None,
    on_progress: Callable[[int, int | None], None] | None = None,
) -> FramesResult:
    """Select, measure and filter frames from a video or a folder of photos; write images and frames.json.

    Args:
        source: a video file (any container / codec FFmpeg reads) or a folder of photos.
        out: the data folder; receives ``images/frame_NNNNN.png`` and ``frames.json``.
        on_progress: called with (frames read, estimated total or None).

    Raises:
        InputError: a missing input, bad options, or an output folder that holds other images.
        FormatError: the input is empty, not a video, or holds an unreadable image.
        DatasetError: no candidate frame survived the filters (nothing is written).
    """
    config = config or FramesConfig()
    config.validate()
    source = Path(source)
    out = Path(out)
    if not source.exists():
        raise InputError(f"input not found: {source}; pass a video file or a folder of photos")
    is_folder = source.is_dir()
    if not is_folder and source.suffix.lower() in IMAGE_SUFFIXES:
        raise InputError(f"{source} is a single image; pass a video or the folder holding the photos")
    _check_output(out, source)

    from nerftwin.capture.photos import list_photos, select_sharpest_photos
    from nerftwin.capture.video import check_video_file, probe_video, select_sharpest

    video_info: dict[str, Any] | None = None
    n_read = [0]

    def progress(done: int, total: int | None) -> None:
        n_read[0] = done
        if on_progress is not None:
            on_progress(done, total)

    unreadable: list[Path] = []
    if is_folder:
        photos = list_photos(source)
        n_available = len(photos)
        candidates = select_sharpest_photos(photos, config.num_frames, progress, unreadable)
    else:
        check_video_file(source)
        info = probe_video(source)
        video_info = {
            "width": info.width,
            "height": info.height,
            "rotation": info.rotation,
            "duration_s": info.duration_s,
            "fps": info.fps,
            "n_frames_header": info.n_frames,
            "codec": info.codec,
        }
        n_available = None
        candidates = select_sharpest(source, config.num_frames, config.sharpness_window, progress)

    out.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=".frames-staging-", dir=out))
    try:
        records: list[dict[str, Any]] = []
        staged: list[Path] = []
        pending: list[Future] = []
        # measuring and PNG encoding (OpenCV, FFT: the GIL is released) overlap with decoding
        with ThreadPoolExecutor(max_workers=WORKERS) as pool:
            for k, cand in enumerate(candidates):
                staged_path = staging / f"candidate_{k:05d}.png"
                staged.append(staged_path)
                pending.append(pool.submit(_stage_candidate, cand.image, staged_path, config))
                if is_folder:
                    records.append({"file": None, "source": cand.path.name, "video_frame": None, "time_s": None})
                else:
                    records.append(
                        {
                            "file": None,
                            "source": source.name,
                            "video_frame": cand.video_frame,
                            "time_s": round(cand.time_s, 6),
                        }
                    )
                while sum(not f.done() for f in pending) > 2 * WORKERS:  # bound the frames held in memory
                    wait([f for f in pending if not f.done()], return_when=FIRST_COMPLETED)
            measured = [f.result() for f in pending]
        for record, values in zip(records, measured):
            mis = values["misalignment"]
            record.update(
                {
                    "sharpness": round(values["sharpness"], 4),
                    "misalignment": None if np.isnan(mis) else round(mis, 4),
                    "exposure": round(values["exposure"], 6),
                    "kept": False,
                    "reason": None,
                }
            )
        under = np.array([v["under"] for v in measured])
        over = np.array([v["over"] for v in measured])
        if is_folder and n_available - len(unreadable) < MIN_READABLE_PHOTOS:
            names = _file_names(unreadable)
            raise DatasetError(
                f"only {n_available - len(unreadable)} of the {n_available} photos in {source} can be read "
                f"(unreadable: {names}); a reconstruction needs at least {MIN_READABLE_PHOTOS}"
            )
        if not records:
            raise DatasetError(f"{source} gave no frames; is the video empty?")
        if not is_folder and n_read[0] < 2:
            raise DatasetError(
                f"{source} has only {n_read[0]} decodable frame; a reconstruction needs at least 2 views, "
                "so pass a longer video (or a folder of photos)"
            )
        reference = decide(records, under, over, config)

        warnings: list[str] = []
        if unreadable:
            names = _file_names(unreadable)
            warnings.append(f"skipped {len(unreadable)} unreadable photo{'s' if len(unreadable) > 1 else ''}: {names}")
        if config.num_frames and len(records) < config.num_frames:
            what = f"{n_available} photos" if is_folder else f"{len(records)} candidate frames"
            warnings.append(f"{source.name} gave only {what}, fewer than --num-frames {config.num_frames}")
        n_kept = sum(r["kept"] for r in records)
        if n_kept == 0:
            counts = {reason: sum(r["reason"] == reason for r in records) for reason in REASONS}
            summary = ", ".join(f"{n} {reason}" for reason, n in counts.items() if n)
            raise DatasetError(
                f"no usable frame in {source}: all {len(records)} candidates were dropped ({summary}); "
                "nothing was written (relax --blur-ratio / --max-misalignment / --max-clipped, or use --keep-*)"
            )
        if n_kept < len(records):
            warnings.append(f"dropped {len(records) - n_kept} of {len(records)} candidates")

        new_images = staging / "images"
        new_images.mkdir()
        j = 0
        for record, path in zip(records, staged):
            if record["kept"]:
                name = FRAME_PATTERN.format(j)
                os.replace(path, new_images / name)
                record["file"] = f"images/{name}"
                j += 1
            else:
                path.unlink()
        _swap_images(out, new_images, staging)
        skipped = [
            {
                "file": None,
                "source": p.name,
                "video_frame": None,
                "time_s": None,
                "sharpness": None,
                "misalignment": None,
                "exposure": None,
                "kept": False,
                "reason": UNREADABLE,
            }
            for p in unreadable
        ]
        document = {
            "source": str(source.resolve()),
            "frames": records + skipped,
            "n_candidates": len(records),
            "n_unreadable": len(skipped),
            "n_kept": n_kept,
            "kind": "photos" if is_folder else "video",
            "video": video_info if video_info is None else {**video_info, "n_frames_decoded": n_read[0]},
            "config": asdict(config),
            "warnings": warnings,
        }
        frames_json = write_json_atomic(out / "frames.json", document)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    plot = None
    if config.plot:
        from nerftwin.capture.plots import plot_frames

        plot = plot_frames(
            records,
            out / "frames.png",
            config.blur_ratio if config.drop_blurry else None,
            config.max_misalignment if config.drop_misaligned else None,
            reference,
        )
    return FramesResult(
        root=out,
        frames_json=frames_json,
        frames=records + skipped,
        n_candidates=len(records),
        n_kept=n_kept,
        warnings=warnings,
        reference=reference,
        plot=plot,
    )


def _file_names(paths: list[Path], limit: int = 10) -> str:
    """The first ``limit`` file names, comma-separated, with "…" when there are more."""
    return ", ".join(p.name for p in paths[:limit]) + (" …" if len(paths) > limit else "")


def _swap_images(out: Path, new_images: Path, staging: Path) -> None:
    """Replace ``out/images`` (only nerftwin frames, checked before) by the staged folder."""
    images = out / "images"
    if images.exists():
        old = staging / "old-images"
        os.replace(images, old)
    os.replace(new_images, images)
