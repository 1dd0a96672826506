"""Calibrated cameras from Middlebury multi-view-stereo files (``*_par.txt``): round trip, errors, the temple set."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from robust_helpers import run_cli
from scipy.spatial.transform import Rotation

from conftest import shared_capture
from nerftwin.capture.pose_folder import pose_from_middlebury
from nerftwin.capture.pose_math import read_middlebury_par
from nerftwin.errors import FormatError, InputError, UnsafePathError
from nerftwin.io.images import write_image
from nerftwin.io.ply import read_ply
from nerftwin.io.transforms import read_transforms
from nerftwin.scene.bounds import sparse_points_box

W, H = 32, 24


def _par_line(name: str, k: np.ndarray, rot: np.ndarray, t: np.ndarray) -> str:
    return " ".join([name, *(f"{v:.17g}" for v in np.concatenate([np.ravel(k), np.ravel(rot), t]))])


def _cameras(n: int, seed: int = 0, shared_k: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(N, 3, 3) K, (N, 3, 3) world-to-camera R and (N, 3) t of cameras around the origin."""
    rng = np.random.default_rng(seed)
    rot = Rotation.random(n, random_state=rng).as_matrix()
    t = rng.normal(size=(n, 3)) + np.array([0.0, 0.0, 3.0])
    f = np.full(n, 40.0) if shared_k else rng.uniform(30.0, 50.0, n)
    k = np.zeros((n, 3, 3))
    k[:, 0, 0], k[:, 1, 1] = f, f * 1.01
    k[:, 0, 2], k[:, 1, 2], k[:, 2, 2] = W / 2 + rng.uniform(-1, 1, n), H / 2 + rng.uniform(-1, 1, n), 1.0
    return k, rot, t


@pytest.fixture
def posed(tmp_path):
    """A data folder with 5 images, a PAR file of 5 cameras with different intrinsics, and those cameras."""
    k, rot, t = _cameras(5)
    names = [f"view{i:02d}.png" for i in range(5)]
    rng = np.random.default_rng(1)
    for name in names:
        write_image(tmp_path / "images" / name, rng.random((H, W, 3)))
    lines = ["5", *(_par_line(n, k[i], rot[i], t[i]) for i, n in enumerate(names))]
    (tmp_path / "cams_par.txt").write_text("\n".join(lines) + "\n")
    return tmp_path, names, k, rot, t


def _expected_c2w(rot: np.ndarray, t: np.ndarray) -> np.ndarray:
    """OpenGL camera-to-world from world-to-camera OpenCV R, t, worked out independently.

    The centre is C = −Rᵀt; the rotation is Rᵀ with its y and z columns negated (OpenCV → OpenGL axes).
    """
    out = np.tile(np.eye(4), (len(rot), 1, 1))
    for i in range(len(rot)):
        out[i, :3, :3] = rot[i].T @ np.diag([1.0, -1.0, -1.0])
        out[i, :3, 3] = -rot[i].T @ t[i]
    return out


def test_round_trip_to_the_same_camera_to_world(posed):
    data, names, k, rot, t = posed
    report = pose_from_middlebury(data, data / "cams_par.txt")
    assert report.method == "middlebury" and report.n_registered == 5 and report.unregistered == []
    loaded = read_transforms(report.transforms)
    np.testing.assert_allclose(loaded.cameras.c2w[:, :3], _expected_c2w(rot, t)[:, :3], atol=1e-10)
    np.testing.assert_allclose(loaded.cameras.fx, k[:, 0, 0])
    np.testing.assert_allclose(loaded.cameras.fy, k[:, 1, 1])
    np.testing.assert_allclose(loaded.cameras.cx, k[:, 0, 2])
    np.testing.assert_allclose(loaded.cameras.cy, k[:, 1, 2])
    assert [p.name for p in loaded.image_paths] == names and loaded.metric is True
    # a camera sees the world through K·[R t]: the projection of a point agrees with the loaded camera's
    point = np.array([0.3, -0.2, 0.1])
    cam = rot[2] @ point + t[2]
    uv = (k[2] @ cam)[:2] / cam[2]
    pose = loaded.cameras.c2w[2]
    local = np.linalg.inv(pose[:3, :3]) @ (point - pose[:3, 3])  # OpenGL camera axes: it looks down −z
    assert uv == pytest.approx(
        [
            loaded.cameras.fx[2] * local[0] / -local[2] + loaded.cameras.cx[2],
            -loaded.cameras.fy[2] * local[1] / -local[2] + loaded.cameras.cy[2],
        ]
    )
    meta = json.loads(report.transforms.read_text())
    assert "fl_x" not in meta and all({"fl_x", "fl_y", "cx", "cy", "w", "h"} <= set(f) for f in meta["frames"])
    assert meta["nerftwin_poses"]["method"] == "middlebury" and meta["nerftwin_poses"]["source"] == "cams_par.txt"


def test_shared_intrinsics_and_images_beside_the_file(tmp_path):
    k, rot, t = _cameras(3, seed=2, shared_k=True)
    k[:, 0, 2], k[:, 1, 2] = 16.0, 12.0
    for i in range(3):
        write_image(tmp_path / f"v{i}.png", np.zeros((H, W, 3)))
    rows = [_par_line(f"v{i}.png", k[i], rot[i], t[i]) for i in range(3)]
    (tmp_path / "p.txt").write_text("3\n" + "\n\n".join(rows) + "\n")  # blank lines between rows are skipped
    table = read_middlebury_par(tmp_path / "p.txt")
    assert table.files == ["v0.png", "v1.png", "v2.png"] and table.lines == [2, 4, 6]
    meta = json.loads(pose_from_middlebury(tmp_path, tmp_path / "p.txt").transforms.read_text())
    assert meta["fl_x"] == 40.0 and meta["cx"] == 16.0 and "fl_x" not in meta["frames"][0]
    assert [f["file_path"] for f in meta["frames"]] == ["v0.png", "v1.png", "v2.png"]


def _line3(change):
    """An edit of the PAR file's lines that changes line 3 (the second camera) only."""
    return lambda lines: [*lines[:2], change(lines[2]), *lines[3:]]


def _set(index: int, value: str):
    """Set token ``index`` of a line (0: the name, 1–9: K, 10–18: R, 19–21: t)."""

    def change(line: str) -> str:
        parts = line.split()
        parts[index] = value
        return " ".join(parts)

    return change


def _scale(first: int, last: int, factor: float):
    """Multiply tokens ``first``..``last - 1`` of a line by ``factor``."""

    def change(line: str) -> str:
        parts = line.split()
        parts[first:last] = [repr(factor * float(v)) for v in parts[first:last]]
        return " ".join(parts)

    return change


E = r"cams_par.txt:3: "


@pytest.mark.parametrize(
    "edit, error, match",
    [
        (lambda ls: ["6", *ls[1:]], FormatError, r"cams_par.txt:1: announces 6 images but 5 image lines follow"),
        (lambda ls: ["4", *ls[1:]], FormatError, r"cams_par.txt:6: line 1 announces 4 images, but more lines follow"),
        (lambda ls: ["five", *ls[1:]], FormatError, r"cams_par.txt:1: the first line must be the number of images"),
        (_line3(lambda line: line.rsplit(" ", 1)[0]), FormatError, E + "21 values"),
        (_line3(_set(5, "x")), FormatError, E + "k22 is 'x', not a number"),
        (_line3(_set(21, "nan")), FormatError, E + "NaN"),
        (_line3(_scale(10, 19, 2.0)), FormatError, E + "R is not a rotation"),
        (_line3(_scale(10, 13, -1.0)), FormatError, E + "R has determinant -1"),  # first row negated: a mirror
        (_line3(_set(7, "0.5")), FormatError, E + "K is not a pinhole"),
        (_line3(_set(1, "-40")), FormatError, E + "focal lengths"),
        (_line3(_set(2, "3")), FormatError, E + "K has a skew"),
        (_line3(_set(0, "view00.png")), FormatError, E + "view00.png is already listed on line 2"),
        (_line3(_set(0, "ghost.png")), InputError, E + "image ghost.png is neither"),
        (_line3(_set(0, "../outside.png")), UnsafePathError, E + "image name '../outside.png' escapes the data folder"),
        (_line3(_set(3, "320")), InputError, E + "principal point .* outside"),
        (lambda ls: [], FormatError, r"is empty"),
    ],
)
def test_errors_name_the_file_and_the_line(posed, edit, error, match):
    data, *_ = posed
    path = data / "cams_par.txt"
    write_image(data.parent / "outside.png", np.zeros((H, W, 3)))  # exists, but outside the data folder
    path.write_text("\n".join(edit(path.read_text().splitlines())) + "\n")
    with pytest.raises(error, match=match) as caught:
        pose_from_middlebury(data, path)
    assert isinstance(caught.value, InputError) and "\n" not in str(caught.value)
    assert not (data / "transforms.json").exists()


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="Middlebury camera file not found"):
        read_middlebury_par(tmp_path / "nope_par.txt")


def test_cli_from_middlebury(posed):
    data, _, _, rot, t = posed
    par = str(data / "cams_par.txt")
    run = run_cli("poses", data, "--from-middlebury", par)
    assert run.returncode == 0, run.stderr
    assert "middlebury" in run.stdout
    # the per-frame intrinsics load back
    info = run_cli("info", data, "--json", columns=200)
    assert info.returncode == 0, info.stderr
    summary = json.loads(info.stdout)
    assert summary["n_images"] == 5 and summary["metric"] is True and summary["resolution"] == [[W, H]]
    bad = run_cli("poses", data, "--from-middlebury", par, "--focal-px", "30", columns=200)
    assert bad.returncode == 1 and "own intrinsics" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1


def test_temple_cameras_import(tmp_path):
    temple = shared_capture("temple")
    for photo in sorted(temple.glob("*.png")):
        (tmp_path / "images").mkdir(exist_ok=True)
        (tmp_path / "images" / photo.name).symlink_to(photo)
    shutil.copy(temple / "templeSR_par.txt", tmp_path)  # transforms.json goes to tmp_path, never into the shared set
    report = pose_from_middlebury(tmp_path, tmp_path / "templeSR_par.txt")
    assert report.n_registered == 16
    cameras = read_transforms(report.transforms).cameras
    assert cameras.fx[0] == pytest.approx(1520.4) and cameras.cy[0] == pytest.approx(246.87)
    assert (cameras.width == 640).all() and (cameras.height == 480).all()
    # every camera looks at the model: the centre of the README's bounding box lies in front, inside the image
    centre = np.array([(-0.073568 + 0.028855) / 2, (0.021728 + 0.181892) / 2, (-0.012445 + 0.062736) / 2])
    for i in range(16):
        local = cameras.c2w[i, :3, :3].T @ (centre - cameras.c2w[i, :3, 3])
        assert local[2] < 0  # OpenGL cameras look down −z
        u = cameras.fx[i] * local[0] / -local[2] + cameras.cx[i]
        v = -cameras.fy[i] * local[1] / -local[2] + cameras.cy[i]
        assert 0 < u < 640 and 0 < v < 480
    radius = np.linalg.norm(cameras.centers - centre, axis=1)
    assert radius.std() < 0.05 * radius.mean()  # a ring of views around the temple
    # the points triangulated with those cameras bound the temple: its published tight box, at most 1.5× it
    tight = np.array([[-0.073568, 0.021728, -0.012445], [0.028855, 0.181892, 0.062736]])
    box = sparse_points_box(read_ply(tmp_path / "sparse_pc.ply").xyz)
    assert (box[0] <= tight[0]).all() and (box[1] >= tight[1]).all()
    assert ((box[1] - box[0]) <= 1.5 * (tight[1] - tight[0])).all()
