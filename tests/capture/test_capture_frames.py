"""The frames stage: quality bar on synthetic videos with known bad frames, frames.json, outputs, errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
from capture_testdata import degraded_capture, object_on_backdrop

from nerftwin.capture.frames import FramesConfig, decide, extract_frames, reference_sharpness, resize_max
from nerftwin.errors import DatasetError, FormatError, InputError
from nerftwin.io.images import read_image, write_image
from nerftwin.io.video import write_video
from nerftwin.synthetic.degrade import overexpose

FRAME_KEYS = {"file", "source", "video_frame", "time_s", "sharpness", "misalignment", "exposure", "kept", "reason"}


@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    return degraded_capture(tmp_path_factory.mktemp("degraded"))


def _scores(frames, truth):
    """Detection rate per defect and false-rejection rate of clean frames."""
    got = [f["reason"] for f in frames]
    rate = lambda kind: np.mean([g == kind for g, t in zip(got, truth) if t == kind])  # noqa: E731
    false = np.mean([g is not None for g, t in zip(got, truth) if t == "clean"])
    return rate("blurry"), rate("misaligned"), false


@pytest.mark.parametrize("kind", ["video", "folder"])
def test_quality_bar_on_synthetic_capture_with_known_bad_frames(capture, tmp_path, kind):
    # 80 frames: 20 blurred (sigma 2–3 px), 20 colour-shifted (3–5 px), 40 clean; the video is H.264 4:2:0
    source = capture.video if kind == "video" else capture.folder
    result = extract_frames(source, tmp_path / "data", FramesConfig(num_frames=0, plot=False))
    assert result.n_candidates == 80
    blur_found, misaligned_found, false_rejections = _scores(result.frames, capture.truth)
    assert blur_found >= 0.95
    assert misaligned_found >= 0.95
    assert false_rejections <= 0.02
    # the measured shift is close to the applied one (within 1 px; colour subsampling reads low) on 95 % of the
    # shifted frames, as many as are found: two encodings of the same frames differ (x264 here), and on some
    # encodings one frame's colour planes, halved by 4:2:0, correlate best near no shift (seen: 1.2 px for 4.0 px)
    errors = []
    for record, truth in zip(result.frames, capture.truth):
        if truth == "misaligned":
            applied = np.linalg.norm(
                capture.shift[record["video_frame"] if kind == "video" else int(record["source"][4:-4])], axis=1
            ).max()
            measured = record["misalignment"]
            errors.append(np.inf if measured is None else abs(measured - applied))
    assert len(errors) == 20
    assert np.mean(np.asarray(errors) <= 1.0) >= 0.95


def test_misalignment_detector_alone_with_blur_kept(capture, tmp_path):
    result = extract_frames(capture.video, tmp_path / "data", FramesConfig(num_frames=0, drop_blurry=False, plot=False))
    truth = capture.truth
    got = [f["reason"] for f in result.frames]
    assert np.mean([g == "misaligned" for g, t in zip(got, truth) if t == "misaligned"]) >= 0.95
    assert np.mean([g is not None for g, t in zip(got, truth) if t == "clean"]) <= 0.02


def test_frames_json_layout_and_images(capture, tmp_path):
    out = tmp_path / "data"
    result = extract_frames(capture.video, out, FramesConfig(num_frames=40, max_size=64))
    document = json.loads((out / "frames.json").read_text())
    assert document["source"] == str(capture.video.resolve())
    assert len(document["frames"]) == 40 == result.n_candidates
    kept = [f for f in document["frames"] if f["kept"]]
    for f in document["frames"]:
        assert set(f) == FRAME_KEYS
        assert f["source"] == "degraded.mp4"
        assert (f["file"] is None) == (not f["kept"]) and (f["reason"] is None) == f["kept"]
    assert [f["file"] for f in kept] == [f"images/frame_{j:05d}.png" for j in range(len(kept))]
    assert sorted(p.name for p in (out / "images").iterdir()) == [f"frame_{j:05d}.png" for j in range(len(kept))]
    assert read_image(out / kept[0]["file"]).shape == (64, 64, 3)
    assert (out / "frames.png").is_file()
    assert not any(p.name.startswith(".") for p in out.iterdir())
    # windows of 2 frames: a blurred frame wins only when both frames of its window are degraded
    for f in document["frames"]:
        i = f["video_frame"]
        partner = i + 1 if i % 2 == 0 else i - 1
        if i in capture.blur:
            assert partner in capture.blur or partner in capture.shift


def test_rerun_replaces_the_frames(capture, tmp_path):
    out = tmp_path / "data"
    extract_frames(capture.video, out, FramesConfig(num_frames=0, plot=False, drop_blurry=False, drop_misaligned=False))
    assert len(list((out / "images").iterdir())) == 80
    result = extract_frames(capture.video, out, FramesConfig(num_frames=10, plot=False))
    assert len(list((out / "images").iterdir())) == result.n_kept <= 10


def test_photo_folder_records(capture, tmp_path):
    result = extract_frames(capture.folder, tmp_path / "data", FramesConfig(num_frames=20, plot=False))
    assert result.n_candidates == 20
    first = result.frames[0]
    assert first["video_frame"] is None and first["time_s"] is None
    assert first["source"].startswith("shot") and first["source"].endswith(".png")


def test_overexposed_frames_are_dropped(capture, tmp_path):
    frames = [overexpose(f, 10.0) if i in (3, 7) else f for i, f in enumerate(capture.clean[:12])]
    video = write_video(tmp_path / "bright.mp4", frames, fps=24.0)
    result = extract_frames(video, tmp_path / "data", FramesConfig(num_frames=0, plot=False))
    assert [f["video_frame"] for f in result.frames if f["reason"] == "overexposed"] == [3, 7]
    assert result.n_kept == 10


def test_a_black_or_white_backdrop_is_not_underexposure(tmp_path):
    # photos of a textured object on black and on white are kept; a crushed and a blown object are not
    shots = {
        "black0": (0, 1.0),
        "black1": (0, 1.0),
        "white0": (255, 1.0),
        "white1": (255, 1.0),
        "crushed": (0, 0.02),
        "blown": (255, 10.0),
    }
    for k, (name, (backdrop, gain)) in enumerate(shots.items()):
        write_image(tmp_path / "photos" / f"{name}.png", object_on_backdrop(backdrop, gain, seed=k)[0])
    result = extract_frames(tmp_path / "photos", tmp_path / "data", FramesConfig(num_frames=0, plot=False))
    reasons = {f["source"][:-4]: f["reason"] for f in result.frames}
    assert reasons == {
        "black0": None,
        "black1": None,
        "white0": None,
        "white1": None,
        "crushed": "underexposed",
        "blown": "overexposed",
    }
    exposure = {f["source"][:-4]: f["exposure"] for f in result.frames}
    assert max(exposure[n] for n in ("black0", "black1", "white0", "white1")) < 0.05  # the object's own clipping


def test_reference_sharpness_by_hand():
    values = np.array([10.0, 1.0, 12.0, 11.0, 9.0, 100.0])
    np.testing.assert_allclose(reference_sharpness(values, 0), np.full(6, 10.5))
    # centred windows of 3, clipped at the ends: [10,1,12] [10,1,12] [1,12,11] [12,11,9] [11,9,100] [11,9,100]
    np.testing.assert_allclose(reference_sharpness(values, 3), [10, 10, 11, 11, 11, 11])
    assert len(reference_sharpness(np.array([]), 3)) == 0


def test_decide_order_and_switches():
    records = [
        {"sharpness": s, "misalignment": m, "exposure": e}
        for s, m, e in [
            (100, 0.1, 0.0),
            (5, 0.2, 0.0),
            (100, 4.0, 0.0),
            (5, 4.0, 0.9),
            (100, None, 0.0),
            (100, 0.1, 0.0),
        ]
    ]
    under = np.array([0, 0, 0, 0.9, 0, 0])
    decide(records, under, np.zeros(6), FramesConfig(blur_context=0))
    assert [r["reason"] for r in records] == [None, "blurry", "misaligned", "underexposed", None, None]
    decide(records, under, np.zeros(6), FramesConfig(blur_context=0, drop_blurry=False, drop_exposure=False))
    assert [r["reason"] for r in records] == [None, None, "misaligned", "misaligned", None, None]
    assert [r["kept"] for r in records] == [True, True, False, False, True, True]


def test_resize_max():
    image = np.zeros((100, 40, 3), np.uint8)
    assert resize_max(image, 50).shape == (50, 20, 3)
    assert resize_max(image, 0) is image and resize_max(image, 200) is image


def test_errors_leave_no_frames_json(tmp_path):
    out = tmp_path / "data"
    with pytest.raises(InputError, match="not found"):
        extract_frames(tmp_path / "missing.mp4", out)
    (tmp_path / "empty.mp4").write_bytes(b"")
    with pytest.raises(FormatError, match="empty"):
        extract_frames(tmp_path / "empty.mp4", out)
    (tmp_path / "text.mov").write_text("not a video at all\n" * 100)
    with pytest.raises(FormatError, match="not a video"):
        extract_frames(tmp_path / "text.mov", out)
    write_image(tmp_path / "one.png", np.zeros((8, 8, 3)))
    with pytest.raises(InputError, match="single image"):
        extract_frames(tmp_path / "one.png", out)
    with pytest.raises(InputError, match="num-frames"):
        extract_frames(tmp_path / "one.png", out, FramesConfig(num_frames=-2))
    assert not (out / "frames.json").exists()


def test_nothing_usable_is_an_error_and_writes_nothing(tmp_path):
    dark = [np.zeros((32, 32, 3), np.uint8)] * 6
    video = write_video(tmp_path / "dark.mp4", dark, fps=10.0)
    out = tmp_path / "data"
    with pytest.raises(DatasetError, match="no usable frame.*6 underexposed"):
        extract_frames(video, out, FramesConfig(num_frames=0))
    assert not (out / "frames.json").exists() and not (out / "images").exists()
    assert list(out.iterdir()) == []  # the staging folder is gone too


def test_too_few_frames_warns(capture, tmp_path):
    video = write_video(tmp_path / "short.mp4", capture.clean[:5], fps=24.0)
    result = extract_frames(video, tmp_path / "data", FramesConfig(num_frames=120, plot=False))
    assert result.n_candidates == 5
    assert any("only 5 candidate frames, fewer than --num-frames 120" in w for w in result.warnings)
    assert json.loads((tmp_path / "data" / "frames.json").read_text())["warnings"] == result.warnings


def test_refuses_to_overwrite_foreign_images(capture, tmp_path):
    out = tmp_path / "data"
    write_image(out / "images" / "my_photo.png", np.zeros((8, 8, 3)))
    with pytest.raises(InputError, match="did not write"):
        extract_frames(capture.video, out)
    with pytest.raises(InputError, match="output's images folder"):
        extract_frames(out / "images", out)
    assert (out / "images" / "my_photo.png").exists()
