"""capture.video: probing, display rotation, sharpest frame per time window (against a decode-everything reference)."""

from __future__ import annotations

import numpy as np
import pytest

from nerftwin.capture.quality import sharpness
from nerftwin.capture.video import (
    decode_all,
    normalise_rotation,
    probe_video,
    rotate_for_display,
    select_sharpest,
    window_of,
)
from nerftwin.errors import FormatError, InputError
from nerftwin.io.video import write_video
from nerftwin.synthetic.degrade import gaussian_blur


def _frames(n: int, h: int = 48, w: int = 64, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    base = (rng.random((h, w + n, 3)) * 255).astype(np.uint8)
    base[..., 1] = base[..., 0]  # shared structure across channels
    return [np.ascontiguousarray(base[:, i : i + w]) for i in range(n)]


@pytest.fixture(scope="module")
def graded_video(tmp_path_factory):
    """24 frames at 12 fps; blur sigma varies per frame so every window has a clear sharpest frame."""
    sigmas = [0.0, 2.0, 1.2, 3.0, 0.6, 2.5] * 4
    frames = [f if s == 0 else gaussian_blur(f, s) for f, s in zip(_frames(24), sigmas)]
    path = write_video(tmp_path_factory.mktemp("video") / "graded.mp4", frames, fps=12.0)
    return path, sigmas


def test_probe(graded_video):
    path, _ = graded_video
    info = probe_video(path)
    assert (info.width, info.height, info.rotation) == (64, 48, 0)
    assert info.fps == pytest.approx(12.0)
    assert info.duration_s == pytest.approx(2.0, abs=0.1)
    assert info.codec == "h264"


def test_select_sharpest_agrees_with_the_reference(graded_video):
    path, sigmas = graded_video
    decoded = decode_all(path)
    duration = probe_video(path).duration_s
    for num in (4, 6, 12):
        candidates = list(select_sharpest(path, num))
        assert [c.window for c in candidates] == list(range(num))
        # reference: every frame decoded to RGB, scored, grouped by window, argmax
        best: dict[int, tuple[float, int]] = {}
        for i, (t, rgb) in enumerate(decoded):
            w = window_of(t, duration, num)
            score = sharpness(rgb)
            if w not in best or score > best[w][0]:
                best[w] = (score, i)
        assert [c.video_frame for c in candidates] == [best[w][1] for w in range(num)]
        for c in candidates:  # and the winner is the least blurred frame of its window
            members = [i for i, (t, _) in enumerate(decoded) if window_of(t, duration, num) == c.window]
            assert sigmas[c.video_frame] == min(sigmas[i] for i in members)
        assert sum(c.n_compared for c in candidates) == len(decoded)
        np.testing.assert_array_equal(candidates[0].image, decoded[candidates[0].video_frame][1])


def test_every_frame_and_sharpness_window(graded_video):
    path, _ = graded_video
    everything = list(select_sharpest(path, 0))
    assert [c.video_frame for c in everything] == list(range(24))
    assert [c.time_s for c in everything] == pytest.approx([i / 12 for i in range(24)])
    narrow = list(select_sharpest(path, 4, sharpness_window=2))
    # windows of 6 frames (0.5 s); the 2 frames nearest each centre (0.25 s + k·0.5 s) are frames 2, 3 (+6k)
    assert [c.n_compared for c in narrow] == [2, 2, 2, 2]
    assert [c.video_frame for c in narrow] == [2, 8, 14, 20]  # sigma 1.2 beats sigma 3.0


def test_more_windows_than_frames_yields_each_frame_once(graded_video):
    path, _ = graded_video
    candidates = list(select_sharpest(path, 100))
    assert [c.video_frame for c in candidates] == list(range(24))


@pytest.mark.parametrize("rotation", [90, 180, 270])
def test_display_rotation_is_applied(tmp_path, rotation):
    frame = np.zeros((32, 48, 3), np.uint8)
    frame[:8, :16] = 255  # a white block in the stored top-left corner
    path = write_video(tmp_path / "rotated.mp4", [frame] * 3, fps=10.0, rotation=rotation)
    info = probe_video(path)
    assert info.rotation == rotation
    assert (info.width, info.height) == ((32, 48) if rotation in (90, 270) else (48, 32))
    image = next(iter(select_sharpest(path, 1))).image
    expected = np.rot90(frame, k=rotation // 90)  # counter-clockwise, as FFmpeg's display matrix
    assert image.shape == expected.shape
    assert np.abs(image.astype(int) - expected.astype(int)).mean() < 8


def test_rotation_helpers():
    assert [normalise_rotation(a) for a in (None, 0.0, 89.6, -90.0, 180.0, 270.2, float("nan"))] == [
        0,
        0,
        90,
        270,
        180,
        270,
        0,
    ]
    a = np.arange(6).reshape(2, 3)
    assert rotate_for_display(a, 0) is a
    np.testing.assert_array_equal(rotate_for_display(a, 90), [[2, 5], [1, 4], [0, 3]])


def test_errors(tmp_path):
    with pytest.raises(InputError, match="not found"):
        probe_video(tmp_path / "missing.mp4")
    (tmp_path / "empty.mp4").write_bytes(b"")
    with pytest.raises(FormatError, match="empty"):
        probe_video(tmp_path / "empty.mp4")
    (tmp_path / "text.mp4").write_text("this is not a video\n" * 50)
    with pytest.raises(FormatError, match="not a video"):
        probe_video(tmp_path / "text.mp4")
    with pytest.raises(InputError):
        list(select_sharpest(tmp_path / "text.mp4", -1))


def _write_timed(path, times, fmt=None):
    """H.264 frames at the given presentation times (variable frame rate), without B-frames."""
    from fractions import Fraction

    import av

    container = av.open(str(path), "w", format=fmt)
    stream = container.add_stream("libx264", rate=30)
    stream.width, stream.height, stream.pix_fmt = 64, 48, "yuv420p"
    stream.time_base = stream.codec_context.time_base = Fraction(1, 1000)
    stream.options = {"bf": "0"}
    for t, image in zip(times, _frames(len(times))):
        frame = av.VideoFrame.from_ndarray(image, format="rgb24")
        frame.pts, frame.time_base = int(round(t * 1000)), Fraction(1, 1000)
        for packet in stream.encode(frame):
            container.mux(packet)
    for packet in stream.encode():
        container.mux(packet)
    container.close()
    return path


def test_variable_frame_rate_windows_are_spread_by_time(tmp_path):
    # 10 frames in the first 0.1 s, then 10 over the next 1.9 s: windows follow time, not frame count
    times = list(np.linspace(0.0, 0.1, 10, endpoint=False)) + list(np.linspace(0.1, 2.0, 10))
    path = _write_timed(tmp_path / "vfr.mp4", times)
    candidates = list(select_sharpest(path, 4))
    duration = probe_video(path).duration_s
    assert [c.window for c in candidates] == [0, 1, 2, 3]
    assert all(window_of(c.time_s, duration, 4) == c.window for c in candidates)
    assert candidates[0].n_compared == 12  # the burst and the next two frames share the first 0.5 s
    assert sum(c.n_compared for c in candidates) == 20


def test_stream_without_duration_is_counted_first(tmp_path):
    path = _write_timed(tmp_path / "raw.h264", [i / 30 for i in range(20)], fmt="h264")
    assert probe_video(path).duration_s is None
    candidates = list(select_sharpest(path, 4))
    assert [c.window for c in candidates] == [0, 1, 2, 3]
    assert sum(c.n_compared for c in candidates) == 20
