import json

import numpy as np
import pytest

from nerftwin.cameras import Cameras, look_at
from nerftwin.errors import FormatError, InputError, UnsafePathError
from nerftwin.io.images import write_image
from nerftwin.io.paths import resolve_inside
from nerftwin.io.transforms import read_blender, read_transforms, write_blender, write_transforms


def _cameras(n: int = 3, distortion: bool = False, shared: bool = True) -> Cameras:
    c2w = np.stack([look_at(np.array([np.cos(a), np.sin(a), 0.5]), np.zeros(3)) for a in np.linspace(0, 2, n)])
    fx = 50.0 if shared else np.linspace(50, 60, n)
    dist = np.array([0.1, -0.02, 0.0, 0.0, 0.001, -0.002]) if distortion else None
    return Cameras(c2w, fx, fx, 16.0, 12.0, 32, 24, dist, "OPENCV" if distortion else "PINHOLE")


def _write_images(root, n, size=(24, 32)):
    names = []
    for i in range(n):
        names.append(f"images/frame_{i:05d}.png")
        write_image(root / names[-1], np.full(size + (3,), i / max(n, 1), dtype=np.float32))
    return names


@pytest.mark.parametrize("distortion,shared", [(False, True), (True, True), (False, False)])
def test_nerfstudio_round_trip(tmp_path, distortion, shared):
    cams = _cameras(3, distortion, shared)
    names = _write_images(tmp_path, 3)
    write_transforms(
        tmp_path / "transforms.json",
        cams,
        names,
        mask_paths=[None, "masks/m1.png", None],
        extra={"metric": True},
        frame_extras=[{"sharpness": float(i)} for i in range(3)],
    )
    raw = json.loads((tmp_path / "transforms.json").read_text())
    assert ("fl_x" in raw) == shared  # shared intrinsics at the top level, else per frame
    data = read_transforms(tmp_path / "transforms.json")
    np.testing.assert_allclose(data.cameras.c2w, cams.c2w)
    np.testing.assert_allclose(data.cameras.fx, cams.fx)
    np.testing.assert_allclose(data.cameras.distortion, cams.distortion)
    assert data.cameras.camera_model == cams.camera_model
    assert data.metric is True
    assert data.mask_paths[0] is None and data.mask_paths[1] == tmp_path / "masks" / "m1.png"
    assert [e["sharpness"] for e in data.frame_extras] == [0.0, 1.0, 2.0]
    assert data.splits is None


def test_instant_ngp_keys(tmp_path):
    names = _write_images(tmp_path, 2)
    doc = {
        "camera_angle_x": 2 * np.arctan(16 / 40.0),  # focal 40 px for a 32 px wide image
        "aabb_scale": 2,
        "scale": 0.5,
        "offset": [0.5, 0.6, 0.5],
        "frames": [
            {"file_path": n, "sharpness": 10.0 + i, "transform_matrix": np.eye(4).tolist()} for i, n in enumerate(names)
        ],
    }
    (tmp_path / "transforms.json").write_text(json.dumps(doc))
    data = read_transforms(tmp_path / "transforms.json")
    np.testing.assert_allclose(data.cameras.fx, 40.0)
    assert data.cameras.width[0] == 32 and data.cameras.height[0] == 24  # read from the image header
    np.testing.assert_allclose(data.cameras.cx, 16.0)
    # world box = ((0.5 ± aabb_scale/2) - offset) / scale, worked out by hand:
    np.testing.assert_allclose(data.scene_box, [[-2.0, -2.2, -2.0], [2.0, 1.8, 2.0]])
    assert data.metadata["aabb_scale"] == 2 and data.frame_extras[1]["sharpness"] == 11.0


def test_split_filenames(tmp_path):
    cams = _cameras(4)
    names = _write_images(tmp_path, 4)
    write_transforms(
        tmp_path / "transforms.json",
        cams,
        names,
        extra={"train_filenames": names[1:], "val_filenames": names[:1], "test_filenames": ["./" + names[0]]},
    )
    data = read_transforms(tmp_path / "transforms.json")
    assert data.splits["train"].tolist() == [1, 2, 3] and data.splits["test"].tolist() == [0]


@pytest.mark.parametrize("bad", ["../../etc/passwd", "/etc/passwd", "images/../../x.png", "C:\\\\windows\\\\x.png"])
def test_escaping_paths_are_refused(tmp_path, bad):
    doc = {"fl_x": 10, "w": 4, "h": 4, "frames": [{"file_path": bad, "transform_matrix": np.eye(4).tolist()}]}
    (tmp_path / "transforms.json").write_text(json.dumps(doc))
    with pytest.raises(UnsafePathError):
        read_transforms(tmp_path / "transforms.json")


def test_resolve_inside_allows_inner_dots(tmp_path):
    assert resolve_inside(tmp_path, "./images/../images/a.png") == tmp_path / "images" / "a.png"


def test_malformed_files(tmp_path):
    path = tmp_path / "transforms.json"
    with pytest.raises(InputError):
        read_transforms(path)
    path.write_text("{not json")
    with pytest.raises(FormatError, match="not valid JSON"):
        read_transforms(path)
    path.write_text(json.dumps({"frames": []}))
    with pytest.raises(FormatError, match="no frames"):
        read_transforms(path)
    path.write_text(
        json.dumps({"fl_x": 1, "w": 2, "h": 2, "frames": [{"file_path": "a.png", "transform_matrix": [[1, 2]]}]})
    )
    with pytest.raises(FormatError, match="shape"):
        read_transforms(path)
    path.write_text(
        json.dumps(
            {
                "fl_x": 1,
                "w": 2,
                "h": 2,
                "frames": [{"file_path": "a.png", "transform_matrix": [[float("nan")] * 4] * 4}],
            }
        )
    )
    with pytest.raises(FormatError, match="NaN"):
        read_transforms(path)
    path.write_text(
        json.dumps({"w": 2, "h": 2, "frames": [{"file_path": "a.png", "transform_matrix": np.eye(4).tolist()}]})
    )
    with pytest.raises(FormatError, match="focal"):
        read_transforms(path)


def test_blender_round_trip_and_extensionless_paths(tmp_path):
    cams = _cameras(5)
    cams = Cameras(cams.c2w, 40.0, 40.0, 16.0, 12.0, 32, 24)
    names = _write_images(tmp_path, 5)
    splits = {"train": np.array([1, 2, 3]), "val": np.array([0]), "test": np.array([0, 4])}
    write_blender(tmp_path, cams, [tmp_path / n for n in names], splits)
    raw = json.loads((tmp_path / "transforms_train.json").read_text())
    assert raw["frames"][0]["file_path"] == "./images/frame_00001"  # no extension, as in NeRF-synthetic
    np.testing.assert_allclose(raw["camera_angle_x"], 2 * np.arctan(16 / 40.0))
    data = read_blender(tmp_path)
    assert len(data.cameras) == 5  # view 0 is in val and test but loaded once
    assert data.image_paths[0].name == "frame_00001.png"
    np.testing.assert_allclose(data.cameras.fx, 40.0)
    got = {s: [data.image_paths[i].name for i in idx] for s, idx in data.splits.items()}
    assert got["test"] == ["frame_00000.png", "frame_00004.png"] and got["val"] == ["frame_00000.png"]


def test_blender_writer_refuses_what_it_cannot_express(tmp_path):
    with pytest.raises(InputError, match="principal point"):
        write_blender(
            tmp_path, Cameras(np.eye(4), 40.0, 40.0, 10.0, 12.0, 32, 24), [tmp_path / "a.png"], {"train": np.array([0])}
        )
