"""Structure from motion on bad input: clear errors naming the file, and nothing half-written."""

import json
import re

import numpy as np
import pytest

from nerftwin.capture.pose_folder import list_frames, pose_with_sfm
from nerftwin.capture.sfm import SfmConfig, resolve_matcher
from nerftwin.errors import DatasetError, FormatError, InputError, NotAvailableError, PoseError
from nerftwin.io.images import write_image

SENTINEL = '{"frames": [], "note": "from an earlier run"}\n'


def folder(tmp_path, images):
    data = tmp_path / "data"
    for name, image in images.items():
        write_image(data / "images" / name, image)
    (data / "transforms.json").write_text(SENTINEL)
    return data


def untouched(data):
    assert (data / "transforms.json").read_text() == SENTINEL
    assert not (data / "sparse").exists() and not (data / "sparse_pc.ply").exists()
    assert not list(data.glob(".nerftwin_sfm_*"))


def test_too_few_images(tmp_path):
    data = folder(tmp_path, {f"{i}.png": np.random.default_rng(i).random((32, 32, 3)) for i in range(2)})
    with pytest.raises(InputError, match="holds 2 usable image"):
        pose_with_sfm(data, SfmConfig())
    untouched(data)
    with pytest.raises(InputError, match="no images/ folder"):
        pose_with_sfm(tmp_path / "empty", SfmConfig())


def test_corrupt_image_is_named(tmp_path):
    data = folder(tmp_path, {f"{i}.png": np.random.default_rng(i).random((32, 32, 3)) for i in range(3)})
    (data / "images" / "broken.png").write_bytes(b"\x89PNG\r\n\x1a\n truncated")
    with pytest.raises(FormatError, match=r"broken.png is not a readable image"):
        pose_with_sfm(data, SfmConfig())
    untouched(data)


def test_mixed_sizes(tmp_path):
    data = folder(
        tmp_path, {"a.png": np.zeros((32, 32, 3)), "b.png": np.zeros((32, 32, 3)), "c.png": np.zeros((24, 32, 3))}
    )
    with pytest.raises(DatasetError, match=r"images/c.png is 32×24 but images/a.png is 32×32"):
        pose_with_sfm(data, SfmConfig())
    untouched(data)


def test_textureless_images(tmp_path):
    data = folder(tmp_path, {f"{i}.png": np.full((64, 64, 3), 0.4 + 0.01 * i) for i in range(4)})
    with pytest.raises(PoseError, match="textureless"):
        pose_with_sfm(data, SfmConfig(max_features=512))
    untouched(data)


def blobs(seed, size=128):
    """A smooth random texture: plenty of SIFT features, none shared with another seed."""
    import cv2

    coarse = np.random.default_rng(seed).random((12, 12, 3)).astype(np.float32)
    return cv2.resize(coarse, (size, size), interpolation=cv2.INTER_CUBIC).clip(0, 1)


def test_unrelated_images_do_not_register(tmp_path):
    data = folder(tmp_path, {f"{i}.png": blobs(i) for i in range(4)})
    with pytest.raises(PoseError) as caught:
        pose_with_sfm(data, SfmConfig(max_features=512))
    message = str(caught.value)
    # a photo set is matched exhaustively: the repair maps those matches again with the global mapper, and the
    # advice leaves out what was tried
    assert re.search(
        r"after 2 attempt\(s\) \(first: failed \(registered only \d of 4 images\); global: failed", message
    )
    assert "--matcher exhaustive" not in message and "more --max-features" in message
    untouched(data)


def test_bad_options(tmp_path):
    import pycolmap

    data = folder(tmp_path, {f"{i}.png": np.random.default_rng(i).random((32, 32, 3)) for i in range(3)})
    with pytest.raises(InputError, match="--matcher"):
        pose_with_sfm(data, SfmConfig(matcher="vocab"))
    with pytest.raises(InputError, match="--camera-model"):
        pose_with_sfm(data, SfmConfig(camera_model="FISHEYE_X"))
    if not pycolmap.has_cuda:
        with pytest.raises(NotAvailableError, match="no CUDA support"):
            pose_with_sfm(data, SfmConfig(device="cuda"))
    untouched(data)


def test_frames_json_chooses_the_frames_and_the_matcher(tmp_path):
    data = folder(tmp_path, {f"frame_{i:05d}.png": np.zeros((8, 8, 3)) for i in range(4)})
    assert list_frames(data) == ([f"images/frame_{i:05d}.png" for i in range(4)], False)
    frames = [
        {
            "file": f"images/frame_{i:05d}.png",
            "video_frame": 10 * i,
            "kept": i != 1,
            "reason": None if i != 1 else "blurry",
        }
        for i in (3, 1, 0)
    ]
    (data / "frames.json").write_text(json.dumps({"source": "v.mp4", "frames": frames}))
    assert list_frames(data) == (["images/frame_00003.png", "images/frame_00000.png"], True)
    assert resolve_matcher("auto", True) == "sequential" and resolve_matcher("auto", False) == "exhaustive"
    assert resolve_matcher("exhaustive", True) == "exhaustive"
    photos = {
        "source": "folder",
        "kind": "photos",
        "frames": [
            {"file": "images/frame_00000.png", "video_frame": None, "kept": True},
            {"file": None, "video_frame": None, "kept": False, "reason": "blurry"},
        ],
    }
    (data / "frames.json").write_text(json.dumps(photos))
    assert list_frames(data) == (["images/frame_00000.png"], False)  # photos: exhaustive matching
    frames.append({"file": "images/gone.png", "kept": True})
    (data / "frames.json").write_text(json.dumps({"source": "v.mp4", "frames": frames}))
    with pytest.raises(DatasetError, match="gone.png, which does not exist"):
        list_frames(data)


def test_colmap_threads_come_from_the_option_then_the_environment(monkeypatch):
    from nerftwin.capture.sfm import THREADS_VARIABLE, check_config, colmap_threads

    monkeypatch.delenv(THREADS_VARIABLE, raising=False)
    assert colmap_threads(-1) == -1  # all cores
    assert colmap_threads(3) == 3
    monkeypatch.setenv(THREADS_VARIABLE, "2")
    assert colmap_threads(-1) == 2  # the variable fills in the default only
    assert colmap_threads(5) == 5
    for bad in ("0", "two", "-3"):
        monkeypatch.setenv(THREADS_VARIABLE, bad)
        with pytest.raises(InputError, match=THREADS_VARIABLE):
            check_config(SfmConfig())
    monkeypatch.delenv(THREADS_VARIABLE)
    with pytest.raises(InputError, match="--num-threads"):
        check_config(SfmConfig(num_threads=0))
