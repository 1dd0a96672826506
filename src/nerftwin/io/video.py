"""Video files through PyAV (FFmpeg): write an MP4 from frames, count and iterate decoded frames."""

from __future__ import annotations

import os
from fractions import Fraction
from pathlib import Path
from typing import Iterable, Iterator

import numpy as np

from nerftwin.errors import FormatError, InputError
from nerftwin.io.atomic import atomic_path
from nerftwin.io.images import to_uint8


def write_video(
    path: str | os.PathLike[str],
    frames: Iterable[np.ndarray],
    fps: float = 30.0,
    crf: int = 18,
    codec: str = "libx264",
    preset: str = "medium",
    rotation: int = 0,
) -> Path:
    """Encode RGB frames to a video file (H.264 in MP4 by default), atomically.

    Args:
        frames: iterable of (H, W, 3) RGB frames, float in [0, 1] or uint8, all the same size.
            H.264 with yuv420p needs even sizes: odd sizes are padded by one edge pixel.
        fps: frame rate.
        crf: constant rate factor (lower is better quality; 18 is visually lossless).
        preset: libx264 speed preset ("ultrafast" ... "veryslow").
        rotation: display rotation in degrees counter-clockwise (FFmpeg's display matrix, as
            phones write it); players rotate the stored frames by this angle. 0 writes none.
    """
    import av

    with atomic_path(path) as tmp:
        container = av.open(str(tmp), mode="w")
        try:
            stream = None
            for frame in frames:
                rgb = to_uint8(np.asarray(frame)[..., :3])
                if rgb.shape[0] % 2 or rgb.shape[1] % 2:
                    rgb = np.pad(rgb, ((0, rgb.shape[0] % 2), (0, rgb.shape[1] % 2), (0, 0)), mode="edge")
                if stream is None:
                    stream = container.add_stream(codec, rate=Fraction(fps).limit_denominator(1001))
                    stream.width, stream.height = rgb.shape[1], rgb.shape[0]
                    stream.pix_fmt = "yuv420p"
                    if codec == "libx264":
                        stream.options = {"crf": str(crf), "preset": preset}
                    if rotation:
                        stream.set_display_rotation(float(rotation))
                for packet in stream.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb), format="rgb24")):
                    container.mux(packet)
            if stream is None:
                raise InputError("cannot write a video with no frames")
            for packet in stream.encode():
                container.mux(packet)
        finally:
            container.close()
    return Path(path)


def iter_video_frames(path: str | os.PathLike[str]) -> Iterator[tuple[float, np.ndarray]]:
    """Decode every frame of the first video stream.

    Yields:
        (time_s, (H, W, 3) uint8 RGB) per decoded frame, in presentation order.
    """
    import av

    path = Path(path)
    if not path.is_file():
        raise InputError(f"video not found: {path}")
    try:
        container = av.open(str(path))
    except Exception as exc:  # PyAV raises FFmpeg's error types
        raise FormatError(f"{path} is not a readable video ({exc})") from exc
    with container:
        if not container.streams.video:
            raise FormatError(f"{path} has no video stream")
        stream = container.streams.video[0]
        for frame in container.decode(stream):
            time_s = float(frame.time) if frame.time is not None else float("nan")
            yield time_s, frame.to_ndarray(format="rgb24")


def count_video_frames(path: str | os.PathLike[str]) -> int:
    """Number of frames in the first video stream, by decoding them all (exact, not the header's)."""
    return sum(1 for _ in iter_video_frames(path))
