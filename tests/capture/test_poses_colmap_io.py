"""Reading COLMAP models (text and binary), the largest-model rule, and --skip-sfm conversion."""

import json

import numpy as np
import pytest

from nerftwin.capture.pose_folder import pose_from_model
from nerftwin.capture.pose_math import opencv_w2c_to_opengl_c2w, transform_points
from nerftwin.errors import FormatError, InputError
from nerftwin.io.colmap import camera_parameters, copy_model, find_models, largest_model, read_colmap_model
from nerftwin.io.images import write_image
from nerftwin.io.ply import read_ply
from nerftwin.io.transforms import read_transforms

S = np.sqrt(0.5)


def write_text_model(folder, n_images=2, camera="1 SIMPLE_RADIAL 64 48 50.0 32.0 24.0 0.01"):
    """A hand-written model: image b.png looking along +z, a.png turned 90° about y."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "cameras.txt").write_text(f"# cameras\n{camera}\n")
    images = [
        "1 1.0 0.0 0.0 0.0 0.0 0.0 2.0 1 b.png\n10.0 12.0 1 15.0 16.0 2\n",
        f"2 {S} 0.0 {S} 0.0 1.0 0.0 0.0 1 a.png\n20.0 22.0 1 25.0 26.0 2\n",
    ]
    for k in range(2, n_images):
        images.append(f"{k + 1} 1.0 0.0 0.0 0.0 {0.1 * k} 0.0 2.0 1 c{k}.png\n\n")
    (folder / "images.txt").write_text("# images\n" + "".join(images))
    (folder / "points3D.txt").write_text(
        "# points\n1 0.1 0.2 0.3 255 128 0 0.5 1 0 2 0\n2 -1.0 0.5 4.0 10 20 30 0.25 1 1 2 1\n"
    )
    return folder


def test_text_model_by_hand(tmp_path):
    model = read_colmap_model(write_text_model(tmp_path / "m"))
    assert model.names == ["a.png", "b.png"] and model.image_ids.tolist() == [2, 1]  # sorted by name
    # qvec (w, x, y, z) = (√½, 0, √½, 0) is +90° about y; t = (1, 0, 0).
    np.testing.assert_allclose(model.w2c[0], [[0, 0, 1, 1], [0, 1, 0, 0], [-1, 0, 0, 0], [0, 0, 0, 1]], atol=1e-12)
    np.testing.assert_allclose(model.w2c[1], [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 2], [0, 0, 0, 1]], atol=1e-12)
    assert model.camera_model == "OPENCV" and model.colmap_camera_model == "SIMPLE_RADIAL"
    np.testing.assert_allclose([model.fx[0], model.fy[0], model.cx[0], model.cy[0]], [50, 50, 32, 24])
    np.testing.assert_allclose(model.distortion[0], [0.01, 0, 0, 0, 0, 0])
    assert model.width.tolist() == [64, 64] and model.height.tolist() == [48, 48]
    np.testing.assert_allclose(model.points_xyz, [[0.1, 0.2, 0.3], [-1.0, 0.5, 4.0]])
    assert model.points_rgb.tolist() == [[255, 128, 0], [10, 20, 30]] and model.points_track_length.tolist() == [2, 2]
    assert model.mean_reprojection_error == pytest.approx(0.375)
    # camera centres −Rᵀt: a = −(first row of R) = (0, 0, −1); b = −t = (0, 0, −2)
    c2w = opencv_w2c_to_opengl_c2w(model.w2c)
    np.testing.assert_allclose(c2w[:, :3, 3], [[0, 0, -1], [0, 0, -2]], atol=1e-12)
    # b looks along COLMAP's +z: its OpenGL −z column is world +z
    np.testing.assert_allclose(-c2w[1, :3, 2], [0, 0, 1], atol=1e-12)


def test_binary_copy_reads_the_same(tmp_path):
    text = read_colmap_model(write_text_model(tmp_path / "m"))
    copy_model(tmp_path / "m", tmp_path / "bin")
    assert (tmp_path / "bin" / "images.bin").is_file()
    binary = read_colmap_model(tmp_path / "bin")
    np.testing.assert_allclose(binary.w2c, text.w2c, atol=1e-12)
    np.testing.assert_allclose(binary.points_xyz, text.points_xyz)
    assert binary.names == text.names
    copy_model(tmp_path / "m", tmp_path / "bin")  # replacing an existing model works too
    assert read_colmap_model(tmp_path / "bin").names == text.names


def test_the_largest_model_is_taken_not_model_0(tmp_path):
    write_text_model(tmp_path / "sparse" / "0", n_images=2)
    write_text_model(tmp_path / "sparse" / "1", n_images=4)
    write_text_model(tmp_path / "sparse" / "2", n_images=3)
    assert [p.name for p in find_models(tmp_path / "sparse")] == ["0", "1", "2"]
    assert largest_model(tmp_path / "sparse").name == "1"
    assert len(read_colmap_model(tmp_path / "sparse")) == 4


@pytest.mark.parametrize(
    "name, params, expected",
    [
        ("SIMPLE_PINHOLE", [10, 4, 3], ("PINHOLE", 10, 10, 4, 3, [0, 0, 0, 0, 0, 0])),
        ("PINHOLE", [10, 11, 4, 3], ("PINHOLE", 10, 11, 4, 3, [0, 0, 0, 0, 0, 0])),
        ("RADIAL", [10, 4, 3, 0.1, 0.2], ("OPENCV", 10, 10, 4, 3, [0.1, 0.2, 0, 0, 0, 0])),
        ("OPENCV", [10, 11, 4, 3, 0.1, 0.2, 0.3, 0.4], ("OPENCV", 10, 11, 4, 3, [0.1, 0.2, 0, 0, 0.3, 0.4])),
        (
            "FULL_OPENCV",
            [10, 11, 4, 3, 0.1, 0.2, 0.3, 0.4, 0.5, 0, 0, 0],
            ("OPENCV", 10, 11, 4, 3, [0.1, 0.2, 0.5, 0, 0.3, 0.4]),
        ),
        (
            "OPENCV_FISHEYE",
            [10, 11, 4, 3, 0.1, 0.2, 0.3, 0.4],
            ("OPENCV_FISHEYE", 10, 11, 4, 3, [0.1, 0.2, 0.3, 0.4, 0, 0]),
        ),
        ("RADIAL_FISHEYE", [10, 4, 3, 0.1, 0.2], ("OPENCV_FISHEYE", 10, 10, 4, 3, [0.1, 0.2, 0, 0, 0, 0])),
    ],
)
def test_camera_parameters(name, params, expected):
    model, fx, fy, cx, cy, dist = camera_parameters(name, np.array(params, dtype=float))
    assert (model, fx, fy, cx, cy) == expected[:5]
    np.testing.assert_allclose(dist, expected[5])


def test_unsupported_and_broken_models(tmp_path):
    with pytest.raises(FormatError, match="FOV is not supported"):
        camera_parameters("FOV", np.array([1.0, 2, 3, 4, 5]))
    with pytest.raises(FormatError, match="rational"):
        camera_parameters("FULL_OPENCV", np.array([10, 11, 4, 3, 0, 0, 0, 0, 0, 0.1, 0, 0]))
    with pytest.raises(InputError, match="no COLMAP model"):
        read_colmap_model(tmp_path)
    with pytest.raises(InputError, match="not found"):
        read_colmap_model(tmp_path / "missing")
    broken = tmp_path / "broken"
    broken.mkdir()
    for name in ("cameras", "images", "points3D"):
        (broken / f"{name}.bin").write_bytes(b"\x07garbage")
    with pytest.raises(FormatError, match="not a readable COLMAP model"):
        read_colmap_model(broken)


def test_skip_sfm_writes_a_z_up_centred_dataset(tmp_path):
    data = tmp_path / "data"
    for name in ("a.png", "b.png", "c.png"):
        write_image(data / "images" / name, np.full((48, 64, 3), 0.5))
    write_text_model(tmp_path / "model")
    report = pose_from_model(data, tmp_path / "model")
    assert report.n_registered == 2 and report.unregistered == ["images/c.png"] and report.n_images == 3
    assert (data / "sparse" / "0" / "cameras.bin").is_file()
    posed = read_transforms(data / "transforms.json")
    meta = json.loads((data / "transforms.json").read_text())
    assert meta["metric"] is False and meta["ply_file_path"] == "sparse_pc.ply" and meta["camera_model"] == "OPENCV"
    assert [p.name for p in posed.image_paths] == ["a.png", "b.png"]
    applied = np.vstack([np.array(meta["applied_transform"]), [0, 0, 0, 1]])
    model = read_colmap_model(tmp_path / "model")
    # applied_transform takes COLMAP's world (cameras and points) into the file's world
    np.testing.assert_allclose(posed.cameras.c2w, applied @ opencv_w2c_to_opengl_c2w(model.w2c), atol=1e-9)
    np.testing.assert_allclose(
        read_ply(data / "sparse_pc.ply").xyz, transform_points(applied, model.points_xyz), atol=1e-5
    )
    np.testing.assert_allclose(posed.cameras.centers.mean(axis=0), 0.0, atol=1e-9)
    up = posed.cameras.c2w[:, :3, 1].mean(axis=0)
    np.testing.assert_allclose(up / np.linalg.norm(up), [0, 0, 1], atol=1e-9)
    assert meta["frames"][0]["colmap_im_id"] == 2 and meta["k1"] == pytest.approx(0.01)
