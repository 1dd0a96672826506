"""The frame filter on real phone frames (../shared/data/fox): real footage must not read as misaligned or blurry."""

from __future__ import annotations

import numpy as np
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
