"""Bad camera-pose inputs to `nerftwin poses`: COLMAP models and pose CSVs. Each fails with one line
naming the file, exit 1, and leaves no transforms.json (the posed data set) behind."""

import numpy as np
import pytest
from robust_helpers import assert_clean_error, assert_no_result, run_cli

from nerftwin.io.images import write_image

CAMERA = "1 PINHOLE 8 6 10.0 10.0 4.0 3.0"


def images_folder(root, n=3):
    (root / "images").mkdir(parents=True)
    for i in range(n):
        write_image(root / "images" / f"f{i}.png", np.full((6, 8, 3), 0.5, np.float32))
    return root


def text_model(folder, images="", camera=CAMERA, points=""):
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "cameras.txt").write_text(f"# cameras\n{camera}\n")
    (folder / "images.txt").write_text(f"# images\n{images}")
    (folder / "points3D.txt").write_text(f"# points\n{points}")
    return folder


def from_model(data, model):
    return run_cli("poses", data, "--skip-sfm", "--colmap-model", model)


def test_colmap_model_without_registered_images(tmp_path):
    data = images_folder(tmp_path / "data")
    model = text_model(tmp_path / "model")
    assert_clean_error(from_model(data, model), model, hint="no registered images")
    assert_no_result(data, "transforms.json", "sparse_pc.ply")


def test_colmap_image_name_outside_the_data_folder(tmp_path):
    data = images_folder(tmp_path / "data")
    write_image(tmp_path / "secret.png", np.zeros((6, 8, 3), np.float32))
    model = text_model(
        tmp_path / "model", images="1 1 0 0 0 0 0 1 1 ../../secret.png\n\n2 1 0 0 0 0.1 0 1 1 f1.png\n\n"
    )
    assert_clean_error(from_model(data, model), "../../secret.png", "COLMAP image name", hint="escapes the data folder")
    assert_no_result(data, "transforms.json", "sparse_pc.ply")


def test_colmap_cameras_file_is_garbage(tmp_path):
    data = images_folder(tmp_path / "data")
    model = text_model(tmp_path / "model", camera="1 PINHOLE eight six ten")
    assert_clean_error(from_model(data, model), model, hint="not a readable COLMAP model")
    assert_no_result(data, "transforms.json", "sparse_pc.ply")


def test_colmap_model_folder_missing(tmp_path):
    data = images_folder(tmp_path / "data")
    assert_clean_error(from_model(data, tmp_path / "nowhere"), tmp_path / "nowhere")
    assert_no_result(data, "transforms.json")


def csv_poses(data, text, *extra):
    (data / "poses.csv").write_text(text)
    return run_cli("poses", data, "--from-csv", data / "poses.csv", "--focal-px", "10", *extra)


def test_csv_missing_columns(tmp_path):
    data = images_folder(tmp_path / "data")
    result = csv_poses(data, "file,tx,ty,tz,qx,qy,qz\nf0.png,0,0,0,0,0,0\n")
    assert_clean_error(result, data / "poses.csv", "qw", hint="header lacks")
    assert_no_result(data, "transforms.json")


def test_csv_value_is_not_a_number(tmp_path):
    data = images_folder(tmp_path / "data")
    result = csv_poses(data, "file,tx,ty,tz,qx,qy,qz,qw\nf0.png,0,zero,0,0,0,0,1\n")
    assert_clean_error(result, f"{data / 'poses.csv'}:2", "ty", hint="not a number")
    assert_no_result(data, "transforms.json")


def test_csv_quaternion_not_unit(tmp_path):
    data = images_folder(tmp_path / "data")
    result = csv_poses(data, "file,tx,ty,tz,qx,qy,qz,qw\nf0.png,0,0,0,0,0,0,0\n")
    assert_clean_error(result, f"{data / 'poses.csv'}:2", hint="unit quaternion")
    assert_no_result(data, "transforms.json")


def test_csv_row_too_short(tmp_path):
    data = images_folder(tmp_path / "data")
    result = csv_poses(data, "file,tx,ty,tz,qx,qy,qz,qw\nf0.png,0,0,0\n")
    assert_clean_error(result, f"{data / 'poses.csv'}:2", hint="values for 8 columns")
    assert_no_result(data, "transforms.json")


def test_csv_file_name_outside_the_data_folder(tmp_path):
    data = images_folder(tmp_path / "data")
    write_image(tmp_path / "secret.png", np.zeros((6, 8, 3), np.float32))
    result = csv_poses(data, "file,tx,ty,tz,qx,qy,qz,qw\n../secret.png,0,0,0,0,0,0,1\n")
    assert_clean_error(result, "../secret.png", "CSV file name", hint="escapes the data folder")
    assert_no_result(data, "transforms.json")


def test_csv_with_infinite_position(tmp_path):
    data = images_folder(tmp_path / "data")
    result = csv_poses(data, "file,tx,ty,tz,qx,qy,qz,qw\nf0.png,inf,0,0,0,0,0,1\n")
    assert_clean_error(result, f"{data / 'poses.csv'}:2", hint="infinite")
    assert_no_result(data, "transforms.json")


@pytest.mark.parametrize("option, value", [("--focal-px", "-10"), ("--fov-deg", "0")])
def test_absurd_intrinsics_options(tmp_path, option, value):
    data = images_folder(tmp_path / "data")
    (data / "poses.csv").write_text("file,tx,ty,tz,qx,qy,qz,qw\nf0.png,0,0,0,0,0,0,1\n")
    result = run_cli("poses", data, "--from-csv", data / "poses.csv", option, value)
    assert_clean_error(result, option.split("-")[-1])
    assert_no_result(data, "transforms.json")
