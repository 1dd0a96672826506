"""Known poses from CSV files: reading, errors with file and line, conventions, relative poses."""

import json

import numpy as np
import pytest
from robust_helpers import run_cli
from scipy.spatial.transform import Rotation

from nerftwin.capture.pose_folder import pose_from_csv
from nerftwin.capture.pose_math import convert_convention, read_pose_csv, write_pose_csv
from nerftwin.errors import DatasetError, FormatError, InputError
from nerftwin.io.images import write_image
from nerftwin.io.transforms import read_transforms
from nerftwin.synthetic import camera_path

HEADER = "file,tx,ty,tz,qx,qy,qz,qw\n"


@pytest.fixture
def frames(tmp_path):
    """A data folder with six small images and their ground-truth OpenGL poses."""
    rng = np.random.default_rng(0)
    for i in range(6):
        write_image(tmp_path / "images" / f"f{i}.png", rng.random((24, 32, 3)))
    cams = camera_path("object", 6, 32)
    return tmp_path, [f"f{i}.png" for i in range(6)], cams.c2w


def test_read_csv_by_hand(tmp_path):
    path = tmp_path / "poses.csv"
    s = np.sqrt(0.5)
    path.write_text(HEADER + f"a.png,1,2,3,0,0,{s},{s}\n# a comment\n\nb.png, 0, 0, 0, 0, 0, 0, 1\n")
    table = read_pose_csv(path)
    assert table.files == ["a.png", "b.png"] and table.lines == [2, 5] and table.intrinsics is None
    np.testing.assert_allclose(
        table.c2w[0, :3, :3], [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]], atol=1e-12
    )  # 90° about z
    np.testing.assert_allclose(table.c2w[0, :3, 3], [1.0, 2.0, 3.0])
    np.testing.assert_allclose(table.c2w[1], np.eye(4))


def test_csv_round_trip_and_intrinsics(tmp_path):
    rng = np.random.default_rng(1)
    poses = np.tile(np.eye(4), (3, 1, 1))
    poses[:, :3, :3] = Rotation.random(3, random_state=rng).as_matrix()
    poses[:, :3, 3] = rng.normal(size=(3, 3))
    write_pose_csv(tmp_path / "p.csv", ["x.png", "y.png", "z.png"], poses)
    np.testing.assert_allclose(read_pose_csv(tmp_path / "p.csv").c2w, poses, atol=1e-10)
    (tmp_path / "k.csv").write_text("file,tx,ty,tz,qx,qy,qz,qw,fl_x,fl_y,cx,cy\nx.png,0,0,0,0,0,0,1,100,101,16,12\n")
    np.testing.assert_allclose(read_pose_csv(tmp_path / "k.csv").intrinsics, [[100, 101, 16, 12]])


@pytest.mark.parametrize(
    "text, match",
    [
        ("file,tx,ty,qx,qy,qz,qw\na.png,0,0,0,0,0,1\n", r"poses.csv:1: header lacks column\(s\) tz"),
        (HEADER + "a.png,0,0,0,0,0,0,1\nb.png,0,0,0,0,0,0.5,0.5\n", r"poses.csv:3: quaternion .* norm 0.707"),
        (HEADER + "a.png,0,zero,0,0,0,0,1\n", r"poses.csv:2: column ty is 'zero', not a number"),
        (HEADER + "a.png,0,0,0,0,0,0,1\na.png,1,0,0,0,0,0,1\n", r"poses.csv:3: a.png is already listed on line 2"),
        (HEADER + "a.png,0,0,0\n", r"poses.csv:2: 4 values for 8 columns"),
        (HEADER + "a.png,0,0,nan,0,0,0,1\n", r"poses.csv:2: NaN"),
        (HEADER, r"header but no pose rows"),
        ("", r"is empty"),
        ("file,tx,ty,tz,qx,qy,qz,qw,fl_x,fl_y,cx,cy\na.png,0,0,0,0,0,0,1,-5,5,1,1\n", r"poses.csv:2: focal"),
    ],
)
def test_csv_errors_name_the_file_and_line(tmp_path, text, match):
    path = tmp_path / "poses.csv"
    path.write_text(text)
    with pytest.raises(FormatError, match=match):
        read_pose_csv(path)


def test_missing_csv(tmp_path):
    with pytest.raises(InputError, match="not found"):
        read_pose_csv(tmp_path / "nope.csv")


@pytest.mark.parametrize("convention", ["opencv", "opengl", "ros"])
def test_known_poses_in_any_convention_give_the_ground_truth(frames, convention):
    data, names, gt = frames
    write_pose_csv(data / "poses.csv", names, convert_convention(gt, "opengl", convention))
    report = pose_from_csv(data, data / "poses.csv", convention=convention, fov_deg=40.0)
    posed = read_transforms(report.transforms)
    np.testing.assert_allclose(posed.cameras.c2w, gt, atol=1e-9)
    assert posed.metric is True and report.n_registered == 6
    assert [p.name for p in posed.image_paths] == names
    assert posed.cameras.fx[0] == pytest.approx(16.0 / np.tan(np.deg2rad(20.0)))
    assert posed.cameras.cx[0] == 16.0 and posed.cameras.cy[0] == 12.0 and posed.cameras.height[0] == 24


def test_relative_poses_from_a_moving_target(frames):
    data, names, gt_relative = frames
    rng = np.random.default_rng(2)
    targets = np.tile(np.eye(4), (6, 1, 1))  # the target moves (a robot carries it) between frames
    targets[:, :3, :3] = Rotation.random(6, random_state=rng).as_matrix()
    targets[:, :3, 3] = rng.normal(size=(6, 3))
    world = targets @ gt_relative  # M_c→w = M_t→w · M_c→t
    write_pose_csv(data / "cam.csv", names, convert_convention(world, "opengl", "opencv"))
    write_pose_csv(data / "target.csv", names[::-1], targets[::-1])  # row order need not match
    report = pose_from_csv(data, data / "cam.csv", convention="opencv", target_csv=data / "target.csv", focal_px=30.0)
    posed = read_transforms(report.transforms)
    np.testing.assert_allclose(posed.cameras.c2w, gt_relative, atol=1e-9)
    assert posed.metadata["nerftwin_poses"]["relative_to"] == "target.csv"
    write_pose_csv(data / "short.csv", names[:3], targets[:3])
    with pytest.raises(DatasetError, match="short.csv has no pose for f3.png"):
        pose_from_csv(data, data / "cam.csv", target_csv=data / "short.csv", focal_px=30.0)


def test_csv_intrinsics_columns_and_errors(frames):
    data, names, gt = frames
    rows = [f"{n},{p[0, 3]},{p[1, 3]},{p[2, 3]},0,0,0,1,40,41,15.5,11.5" for n, p in zip(names, gt)]
    (data / "k.csv").write_text("file,tx,ty,tz,qx,qy,qz,qw,fl_x,fl_y,cx,cy\n" + "\n".join(rows) + "\n")
    posed = read_transforms(pose_from_csv(data, data / "k.csv", convention="opengl").transforms)
    assert posed.cameras.fx[0] == 40 and posed.cameras.fy[0] == 41 and posed.cameras.cx[0] == 15.5
    write_pose_csv(data / "p.csv", names, gt)
    with pytest.raises(InputError, match="--focal-px or --fov-deg"):
        pose_from_csv(data, data / "p.csv", convention="opengl")
    (data / "missing.csv").write_text(HEADER + "f0.png,0,0,0,0,0,0,1\nghost.png,0,0,0,0,0,0,1\n")
    before = (data / "transforms.json").read_bytes()
    with pytest.raises(DatasetError, match=r"missing.csv:3: image ghost.png"):
        pose_from_csv(data, data / "missing.csv", focal_px=30.0)
    assert (data / "transforms.json").read_bytes() == before  # nothing half-written


def test_cli_known_poses(frames):
    data, names, gt = frames
    write_pose_csv(data / "poses.csv", names, convert_convention(gt, "opengl", "ros"))
    run = run_cli("poses", data, "--from-csv", data / "poses.csv", "--convention", "ros", "--fov-deg", "40")
    assert run.returncode == 0, run.stderr
    meta = json.loads((data / "transforms.json").read_text())
    assert meta["metric"] is True and len(meta["frames"]) == 6
    np.testing.assert_allclose(np.array([f["transform_matrix"] for f in meta["frames"]]), gt, atol=1e-9)
    bad = run_cli("poses", data, "--target-csv", data / "poses.csv")
    assert bad.returncode == 1 and "needs --from-csv" in bad.stderr
