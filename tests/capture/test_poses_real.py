"""Structure from motion on real photos (the Sceaux facade, 11 photos with a calibrated K): all register."""

import numpy as np
import pytest

from conftest import shared_capture
from nerftwin.capture.pose_folder import pose_with_sfm
from nerftwin.capture.sfm import SfmConfig
from nerftwin.io.transforms import read_transforms

pytestmark = pytest.mark.slow(25)


@pytest.mark.slow
def test_sceaux_photos_all_register(tmp_path):
    source = shared_capture("sceaux")
    (tmp_path / "images").mkdir()
    photos = sorted(source.glob("*.JPG"))
    for photo in photos:
        (tmp_path / "images" / photo.name).symlink_to(photo)
    report = pose_with_sfm(tmp_path, SfmConfig(max_image_size=800, max_features=2048, camera_model="SIMPLE_RADIAL"))
    assert report.sfm is not None and report.sfm.matcher == "exhaustive"  # photos, no frames.json
    assert report.n_registered == len(photos) == 11
    posed = read_transforms(tmp_path / "transforms.json")
    focal = float(np.loadtxt(source / "K.txt")[0, 0])  # the owner's calibration, 2905.88 px
    assert posed.cameras.fx[0] == pytest.approx(focal, rel=0.05)
    assert posed.cameras.width[0] == 2832 and posed.cameras.cx[0] == pytest.approx(1416.0)
