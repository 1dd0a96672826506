import json

import numpy as np
import pytest
from robust_helpers import run_cli
from scipy.spatial.transform import Rotation

from nerftwin.errors import InputError
from nerftwin.plan.capture import CaptureConfig, capture_radius, plan_capture, write_capture_csv


def test_structured_plan_of_002():
    lo, hi = np.array([-0.1, -0.2, 0.0]), np.array([0.1, 0.2, 0.3])
    plan = plan_capture(lo, hi, CaptureConfig(radius=1.0))
    assert len(plan["poses"]) == 12 * 9
    np.testing.assert_allclose(plan["latitudes"], np.arange(-80, 81, 20))  # 9 latitudes 20° apart
    lons = sorted({p["longitude_deg"] for p in plan["poses"]})
    np.testing.assert_allclose(lons, np.arange(0, 360, 30))  # 12 longitudes 30° apart
    centre = np.array(plan["center"])
    for pose in plan["poses"]:
        m = np.array(pose["transform_matrix"])
        eye = m[:3, 3]
        assert np.linalg.norm(eye - centre) == pytest.approx(1.0)
        np.testing.assert_allclose(
            -m[:3, 2], (centre - eye) / np.linalg.norm(centre - eye), atol=1e-12
        )  # looks down -z at the centre
        assert m[2, 1] > 0  # image up points towards world +z
        elevation = np.degrees(np.arcsin((eye - centre)[2]))
        assert elevation == pytest.approx(pose["latitude_deg"])


def test_radius_from_fov_fills_the_view():
    lo, hi = np.zeros(3), np.ones(3)
    r = capture_radius(lo, hi, 60.0, 0.5)
    sphere = np.sqrt(3) / 2
    assert np.degrees(2 * np.arcsin(sphere / r)) == pytest.approx(30.0)  # the sphere spans half of 60°


def test_csv_round_trip(tmp_path):
    from nerftwin.capture.pose_math import read_pose_csv

    plan = plan_capture(np.zeros(3), np.ones(3), CaptureConfig(longitudes=4, latitudes=2, radius=2.0))
    path = write_capture_csv(tmp_path / "poses.csv", plan)
    rows = path.read_text().strip().splitlines()
    assert rows[0] == "file,tx,ty,tz,qx,qy,qz,qw" and len(rows) == 9
    for row, pose in zip(rows[1:], plan["poses"]):
        name, *values = row.split(",")
        values = np.array(values, dtype=float)
        m = np.array(pose["transform_matrix"])
        assert name == pose["name"] + ".png"
        np.testing.assert_allclose(values[:3], m[:3, 3], atol=1e-8)
        np.testing.assert_allclose(Rotation.from_quat(values[3:]).as_matrix(), m[:3, :3], atol=1e-7)
    table = read_pose_csv(path)  # what `nerftwin poses --from-csv` reads
    assert len(table.files) == 8
    np.testing.assert_allclose(table.c2w, [p["transform_matrix"] for p in plan["poses"]], atol=1e-9)


def test_errors():
    with pytest.raises(InputError):
        plan_capture(np.ones(3), np.zeros(3))
    with pytest.raises(InputError):
        plan_capture(np.zeros(3), np.ones(3), CaptureConfig(lat_range=(-90, 90)))
    with pytest.raises(InputError):
        capture_radius(np.zeros(3), np.ones(3), 0.0, 0.5)


def test_cli_capture(tmp_path):
    result = run_cli(
        "plan", "capture", "--bbox", "0,0,0,0.2,0.2,0.2", "-o", tmp_path / "poses.json", "--csv", tmp_path / "poses.csv"
    )
    assert result.returncode == 0, result.stderr
    assert len(json.loads((tmp_path / "poses.json").read_text())["poses"]) == 108
    assert len((tmp_path / "poses.csv").read_text().splitlines()) == 109
    bad = run_cli("plan", "capture", "--bbox", "0,0,0,1,1")
    assert bad.returncode == 1 and "--bbox must be 6" in bad.stderr
