"""Bad inputs to `nerftwin frames`: each fails with one line naming the file, exit code 1, and no
frames.json (the file that marks a finished frames stage) or half-written image is left behind —
except unreadable photos among enough readable ones, which are skipped with a warning."""

import errno
import json

import numpy as np
import pytest
from robust_helpers import assert_clean_error, assert_no_result, run_cli, tiny_video

from nerftwin.io.images import write_image


def frames(source, out, *extra):
    return run_cli("frames", source, "-o", out, "--no-plot", *extra)


def test_missing_video(tmp_path):
    result = frames(tmp_path / "nothing.mp4", tmp_path / "data")
    assert_clean_error(result, tmp_path / "nothing.mp4", hint="pass a video file")
    assert_no_result(tmp_path / "data", "frames.json", "images")


def test_empty_video_file(tmp_path):
    (tmp_path / "empty.mp4").write_bytes(b"")
    result = frames(tmp_path / "empty.mp4", tmp_path / "data")
    assert_clean_error(result, tmp_path / "empty.mp4", hint="0 bytes")
    assert_no_result(tmp_path / "data", "frames.json", "images")


def test_truncated_video(tmp_path):
    good = tiny_video(tmp_path / "good.mp4", 12).read_bytes()
    (tmp_path / "cut.mp4").write_bytes(good[: len(good) // 3])
    result = frames(tmp_path / "cut.mp4", tmp_path / "data")
    assert_clean_error(result, tmp_path / "cut.mp4")
    assert_no_result(tmp_path / "data", "frames.json", "images")


def test_text_file_named_like_a_video(tmp_path):
    (tmp_path / "notes.mp4").write_text("these are my notes, not a video\n" * 20)
    result = frames(tmp_path / "notes.mp4", tmp_path / "data")
    assert_clean_error(result, tmp_path / "notes.mp4", hint="not a video")
    assert_no_result(tmp_path / "data", "frames.json", "images")


def test_video_with_no_decodable_frame(tmp_path):
    data = bytearray(tiny_video(tmp_path / "good.mp4", 6).read_bytes())
    at = data.index(b"mdat")  # keep the container and its index, wipe every coded frame
    size = int.from_bytes(data[at - 4 : at], "big")
    data[at + 4 : at - 4 + size] = bytes(size - 8)
    path = tmp_path / "hollow.mp4"
    path.write_bytes(bytes(data))
    result = frames(path, tmp_path / "data")
    assert_clean_error(result, path, hint="no decodable video frame")
    assert_no_result(tmp_path / "data", "frames.json", "images")


def test_video_with_a_single_frame(tmp_path):
    path = tiny_video(tmp_path / "one.mp4", 1)
    result = frames(path, tmp_path / "data")
    assert_clean_error(result, path, hint="at least 2")
    assert_no_result(tmp_path / "data", "frames.json", "images")


def test_photos_of_mixed_sizes(tmp_path):
    photos = tmp_path / "photos"
    photos.mkdir()
    write_image(photos / "a.png", np.full((24, 32, 3), 0.5, np.float32))
    write_image(photos / "b.png", np.full((24, 32, 3), 0.4, np.float32))
    write_image(photos / "c.png", np.full((30, 40, 3), 0.6, np.float32))
    result = frames(photos, tmp_path / "data", "--keep-blurry")
    assert_clean_error(result, "c.png", hint="same size")
    assert_no_result(tmp_path / "data", "frames.json", "images")


@pytest.mark.parametrize("suffix, magic", [(".png", b"\x89PNG\r\n\x1a\n"), (".jpg", b"\xff\xd8\xff\xe0")])
def test_corrupt_photo(tmp_path, suffix, magic):
    photos = tmp_path / "photos"
    photos.mkdir()
    write_image(photos / f"a{suffix}", np.full((24, 32, 3), 0.5, np.float32))
    (photos / f"b{suffix}").write_bytes(magic + b"\x00garbage" * 10)  # right signature, broken body
    result = frames(photos, tmp_path / "data")  # one readable photo left: too few to go on
    assert_clean_error(result, f"b{suffix}", hint="only 1 of the 2 photos")
    assert_no_result(tmp_path / "data", "frames.json", "images")


def test_a_corrupt_photo_among_eight_is_skipped_with_a_warning(tmp_path):
    photos = tmp_path / "photos"
    photos.mkdir()
    rng = np.random.default_rng(0)
    for k in range(8):
        write_image(photos / f"p{k}.png", np.repeat(rng.uniform(size=(24, 32, 1)), 3, axis=2).astype(np.float32))
    (photos / "p3.png").write_bytes(b"\x89PNG\r\n\x1a\n" + b"\x00garbage" * 10)
    result = frames(photos, tmp_path / "data", "--keep-blurry", "--num-frames", "0")
    assert result.code == 0, result.stderr
    assert "skipped 1 unreadable photo: p3.png" in " ".join((result.stdout + result.stderr).split())
    doc = json.loads((tmp_path / "data" / "frames.json").read_text())
    assert sum(r["kept"] for r in doc["frames"]) == 7 and len(list((tmp_path / "data" / "images").iterdir())) == 7
    assert [r["source"] for r in doc["frames"] if r["reason"] == "unreadable"] == ["p3.png"]


def test_folder_without_photos(tmp_path):
    (tmp_path / "photos").mkdir()
    (tmp_path / "photos" / "readme.txt").write_text("no photos here")
    result = frames(tmp_path / "photos", tmp_path / "data")
    assert_clean_error(result, tmp_path / "photos", hint="holds no images")
    assert_no_result(tmp_path / "data", "frames.json", "images")


@pytest.mark.parametrize("option, value", [("--num-frames", "-3"), ("--max-size", "4"), ("--blur-ratio", "1.5")])
def test_absurd_frames_options(tmp_path, option, value):
    video = tiny_video(tmp_path / "v.mp4", 4)
    result = frames(video, tmp_path / "data", option, value)
    assert_clean_error(result, option)
    assert_no_result(tmp_path / "data", "frames.json", "images")


def test_disk_full_while_writing_frames_json(tmp_path, monkeypatch):
    import nerftwin.io.atomic as atomic

    video = tiny_video(tmp_path / "v.mp4", 6)
    real_write = atomic.Path.write_bytes

    def full_disk(self, data):
        if self.name.startswith(".frames."):  # frames.json's temporary file: half written, then ENOSPC
            real_write(self, data[: len(data) // 2])
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_write(self, data)

    monkeypatch.setattr(atomic.Path, "write_bytes", full_disk)
    result = frames(video, tmp_path / "data", "--keep-blurry")
    assert_clean_error(result, tmp_path / "data" / "frames.json", hint="free disk space")
    assert_no_result(tmp_path / "data", "frames.json")


def test_large_video_is_streamed_and_downscaled(tmp_path):
    """A 2560×1440 video (a small stand-in for 8K): frames come out no larger than --max-size."""
    import cv2

    from nerftwin.io.images import read_image_size
    from nerftwin.io.video import write_video

    rng = np.random.default_rng(1)
    smooth = cv2.resize(rng.integers(0, 255, (18, 32), dtype=np.uint8), (2560, 1440), interpolation=cv2.INTER_CUBIC)
    base = np.repeat(smooth[:, :, None], 3, axis=2)  # compressible, so encoding stays cheap
    video = write_video(
        tmp_path / "big.mp4", (np.roll(base, 8 * i, axis=1) for i in range(2)), fps=10, preset="ultrafast", crf=35
    )
    result = frames(
        video, tmp_path / "data", "--max-size", "320", "--num-frames", "2", "--keep-blurry", "--keep-exposure"
    )
    assert result.code == 0, result.stderr
    written = sorted((tmp_path / "data" / "images").iterdir())
    assert len(written) == 2 and all(read_image_size(p) == (320, 180) for p in written)
