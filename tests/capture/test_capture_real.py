"""The frame filter on real photos: phone frames (../shared/data/fox) must not read as misaligned or blurry, and
photos of an object on a black backdrop (../shared/data/temple) must not read as underexposed."""

from __future__ import annotations

import json

import numpy as np
from robust_helpers import run_cli

from conftest import shared_capture
from nerftwin.capture.frames import FramesConfig, extract_frames
from nerftwin.capture.photos import list_photos


def test_real_phone_frames_are_kept(tmp_path):
    fox = shared_capture("fox")
    folder = tmp_path / "fox"
    folder.mkdir()
    for path in list_photos(fox / "images")[:10]:
        (folder / path.name).symlink_to(path)
    result = extract_frames(folder, tmp_path / "data", FramesConfig(num_frames=0, max_size=480, plot=False))
    assert result.n_candidates == 10
    misalignment = np.array([f["misalignment"] for f in result.frames], dtype=float)
    assert np.all(misalignment < 0.75)  # aligned real frames measure a fraction of a pixel
    assert result.n_kept >= 9


def test_object_on_a_black_backdrop_keeps_every_photo(tmp_path):
    temple = shared_capture("temple")  # 16 photos of a plaster temple on black, 45–70 % of each frame clipped
    run = run_cli("frames", temple, "-o", tmp_path / "x")
    assert run.returncode == 0, run.stderr
    document = json.loads((tmp_path / "x" / "frames.json").read_text())
    assert document["n_candidates"] == 16
    assert [f["reason"] for f in document["frames"]] == [None] * 16
    assert len(list((tmp_path / "x" / "images").glob("frame_*.png"))) == 16
