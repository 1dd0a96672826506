"""Video decoding for capture (PyAV / FFmpeg): probing, rotation metadata, sharpest frame per window.

Frames are spread over the video by time (so variable-frame-rate videos are sampled evenly): the
video's duration is split into ``num_frames`` equal windows and each window contributes its
sharpest frame (variance of the Laplacian of the luma plane), not blindly every k-th frame. The
video is decoded once; only the frames that win their window are converted to RGB.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from nerftwin.errors import FormatError, InputError


@dataclass
class VideoInfo:
    """What the container says about its first video stream.

    Attributes:
        path: the video file.
        width, height: size of the frames as displayed (after rotation), in pixels.
        rotation: display rotation in degrees counter-clockwise (0, 90, 180 or 270), from the
            stream's display matrix (phones write it for portrait videos).
        duration_s: duration in seconds, or None when the container does not say.
        fps: average frame rate, or None when unknown.
        n_frames: frame count from the header (an estimate; 0 when the container does not say).
        codec: the codec's name.
    """

    path: Path
    width: int
    height: int
    rotation: int
    duration_s: float | None
    fps: float | None
    n_frames: int
    codec: str


@dataclass
class Candidate:
    """The sharpest frame of one window.

    Attributes:
        window: index of the window (0-based).
        video_frame: index of the frame in the video's presentation order.
        time_s: presentation time in seconds from the start of the stream.
        luma_sharpness: variance of the Laplacian of the frame's luma plane (used for the ranking).
        n_compared: how many frames of the window were compared.
        image: (H, W, 3) uint8 RGB, rotated for display.
    """

    window: int
    video_frame: int
    time_s: float
    luma_sharpness: float
    n_compared: int
    image: np.ndarray


def check_video_file(path: str | os.PathLike[str]) -> Path:
    """Refuse a missing, empty or non-file path with a one-line error."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"video not found: {path}")
    if not path.is_file():
        raise InputError(f"{path} is not a file")
    if path.stat().st_size == 0:
        raise FormatError(f"{path} is empty (0 bytes); pass a video file FFmpeg can read")
    return path


def _open(path: Path):
    import av

    try:
        container = av.open(str(path))
    except Exception as exc:  # PyAV raises FFmpeg's error types
        raise FormatError(f"{path} is not a video FFmpeg can read ({type(exc).__name__}: {exc})") from exc
    if not container.streams.video:
        container.close()
        raise FormatError(f"{path} has no video stream")
    return container


def _stream_rotation(container, stream) -> int:
    """Display rotation (degrees CCW, multiple of 90) of the stream, from the first frame's display matrix."""
    try:
        for frame in container.decode(stream):
            return normalise_rotation(frame.rotation)
    except Exception as exc:
        raise FormatError(
            f"{container.name} has no decodable video frame ({type(exc).__name__}: {exc}); "
            "the file is damaged or incomplete: copy or export it again"
        ) from exc
    raise FormatError(f"{container.name} has a video stream but no decodable frames; copy or export the video again")


def normalise_rotation(angle: float | None) -> int:
    """Round a display-matrix angle (degrees CCW) to 0, 90, 180 or 270."""
    if angle is None or not math.isfinite(angle):
        return 0
    return int(round(angle / 90.0)) % 4 * 90


def probe_video(path: str | os.PathLike[str]) -> VideoInfo:
    """Read a video's header (and its first frame, for the rotation).

    Raises:
        InputError: the path is missing or not a file.
        FormatError: the file is empty, not a video, or has no decodable video frames.
    """
    path = check_video_file(path)
    container = _open(path)
    with container:
        stream = container.streams.video[0]
        duration = None
        if stream.duration is not None and stream.time_base is not None:
            duration = float(stream.duration * stream.time_base)
        elif container.duration is not None:
            duration = container.duration / 1_000_000.0
        rate = stream.average_rate or stream.guessed_rate
        fps = float(rate) if rate else None
        width, height = stream.codec_context.width, stream.codec_context.height
        codec = stream.codec_context.name
        n_frames = int(stream.frames or 0)
        rotation = _stream_rotation(container, stream)
    if rotation in (90, 270):
        width, height = height, width
    return VideoInfo(
        path=path,
        width=width,
        height=height,
        rotation=rotation,
        duration_s=duration if duration and duration > 0 else None,
        fps=fps,
        n_frames=n_frames,
        codec=codec,
    )


def rotate_for_display(image: np.ndarray, rotation: int) -> np.ndarray:
    """Rotate a stored frame counter-clockwise by ``rotation`` degrees (FFmpeg's display matrix).

    Args:
        image: (H, W, ...) array.
        rotation: 0, 90, 180 or 270.
    """
    k = normalise_rotation(rotation) // 90
    return np.ascontiguousarray(np.rot90(image, k=k)) if k else image


_LUMA_FORMATS = (
    "yuv420p",
    "yuvj420p",
    "yuv422p",
    "yuvj422p",
    "yuv444p",
    "yuvj444p",
    "yuv440p",
    "yuvj440p",
    "yuv411p",
    "yuv410p",
    "nv12",
    "nv21",
    "gray",
)


def luma_sharpness(frame) -> float:
    """Variance of the Laplacian of a decoded frame's luma (Y) plane, without colour conversion.

    Args:
        frame: an ``av.VideoFrame``; 8-bit planar YUV is read in place, other formats are
            converted to grey first.
    """
    from nerftwin.capture.quality import sharpness

    if frame.format.name in _LUMA_FORMATS:
        plane = frame.planes[0]
        luma = np.frombuffer(plane, np.uint8).reshape(-1, plane.line_size)[: plane.height, : plane.width]
        return sharpness(luma)
    return sharpness(frame.to_ndarray(format="gray"))


def _frame_time(frame, index: int, fps: float | None, start: float) -> float:
    if frame.time is not None:
        return float(frame.time) - start
    return index / fps if fps else float(index)


_EPS = 1e-6
"""Tolerance (seconds, or window units) so that frames exactly on a boundary fall on a fixed side."""


def window_of(time_s: float, duration_s: float, num_windows: int) -> int:
    """Index of the time window (of ``num_windows`` equal windows over the duration) holding ``time_s``."""
    if duration_s <= 0:
        return 0
    return min(num_windows - 1, max(0, int(math.floor(time_s / duration_s * num_windows + _EPS))))


def in_scoring_window(
    time_s: float, window: int, duration_s: float, num_windows: int, half_width_s: float | None
) -> bool:
    """Whether a frame takes part in its window's comparison (all, or those near the centre)."""
    if half_width_s is None:
        return True
    centre = (window + 0.5) * duration_s / num_windows
    return centre - half_width_s - _EPS <= time_s < centre + half_width_s - _EPS


def count_frames(path: str | os.PathLike[str]) -> tuple[int, float]:
    """(number of frames, time of the last frame in s from the stream start), by decoding every frame.

    Used when the container does not state a duration (raw elementary streams); frames are not
    converted, so this costs one decode pass.
    """
    info = probe_video(path)
    container = _open(info.path)
    last, n = 0.0, 0
    with container:
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        start = _stream_start(stream)
        for n, frame in enumerate(container.decode(stream), start=1):
            last = max(last, _frame_time(frame, n - 1, info.fps, start))
    if n == 0:
        raise FormatError(f"{info.path} has a video stream but no decodable frames")
    return n, last


def _stream_start(stream) -> float:
    """Start time of a stream in seconds (0 when unknown)."""
    if stream.start_time is not None and stream.time_base is not None:
        return float(stream.start_time * stream.time_base)
    return 0.0


def select_sharpest(
    path: str | os.PathLike[str],
    num_frames: int,
    sharpness_window: int | None = None,
    on_progress: Callable[[int, int | None], None] | None = None,
) -> Iterator[Candidate]:
    """Decode a video once and yield, per time window, its sharpest frame.

    Args:
        path: the video file.
        num_frames: number of equal time windows; 0 yields every frame (each its own window).
        sharpness_window: compare only the ``sharpness_window`` frames nearest each window's
            centre (by the average frame rate) instead of the whole window; None = whole window.
        on_progress: called with (frames decoded, estimated total or None) as decoding goes.

    Yields:
        Candidates in time order; a window without any frame yields nothing.
    """
    if num_frames < 0:
        raise InputError(f"num_frames must be 0 (every frame) or positive, got {num_frames}")
    if sharpness_window is not None and sharpness_window < 1:
        raise InputError(f"sharpness_window must be at least 1 frame, got {sharpness_window}")
    info = probe_video(path)
    duration = info.duration_s
    if num_frames > 0 and duration is None:
        _, last = count_frames(path)
        duration = last + (1.0 / info.fps if info.fps else 1e-3)
    total_estimate = info.n_frames or (round(duration * info.fps) if duration and info.fps else None)
    half_width = None
    if sharpness_window is not None and info.fps:
        half_width = 0.5 * sharpness_window / info.fps

    container = _open(info.path)
    with container:
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        start = _stream_start(stream)
        best = None  # (window, sharpness, index, time, frame, n_compared)
        index = -1
        try:
            for index, frame in enumerate(container.decode(stream)):
                time_s = _frame_time(frame, index, info.fps, start)
                if on_progress is not None and index % 8 == 0:
                    on_progress(index + 1, total_estimate)
                if num_frames == 0:
                    yield Candidate(index, index, time_s, luma_sharpness(frame), 1, _to_display(frame, info.rotation))
                    continue
                window = window_of(time_s, duration, num_frames)
                if best is not None and window != best[0]:
                    yield _emit(best, info.rotation)
                    best = None
                if not in_scoring_window(time_s, window, duration, num_frames, half_width):
                    continue
                score = luma_sharpness(frame)
                if best is None:
                    best = [window, score, index, time_s, frame, 1]
                else:
                    best[5] += 1
                    if score > best[1]:
                        best[1:5] = [score, index, time_s, frame]
        except Exception as exc:
            import av

            if not isinstance(exc, av.FFmpegError):
                raise
            raise FormatError(
                f"{info.path} could not be decoded past frame {index + 1} ({exc}); "
                "the file is damaged: copy or export it again"
            ) from exc
        if best is not None:
            yield _emit(best, info.rotation)
        if on_progress is not None:
            on_progress(index + 1, index + 1)


def _to_display(frame, rotation: int) -> np.ndarray:
    return rotate_for_display(frame.to_ndarray(format="rgb24"), rotation)


def _emit(best: list, rotation: int) -> Candidate:
    window, score, index, time_s, frame, n = best
    return Candidate(window, index, time_s, score, n, _to_display(frame, rotation))


def decode_all(path: str | os.PathLike[str]) -> list[tuple[float, np.ndarray]]:
    """Reference decoder: every frame as (time_s from the stream start, (H, W, 3) uint8 RGB for display).

    Slow and memory-hungry; for tests of :func:`select_sharpest` on small videos.
    """
    info = probe_video(path)
    container = _open(info.path)
    with container:
        stream = container.streams.video[0]
        start = _stream_start(stream)
        return [
            (_frame_time(f, i, info.fps, start), _to_display(f, info.rotation))
            for i, f in enumerate(container.decode(stream))
        ]
