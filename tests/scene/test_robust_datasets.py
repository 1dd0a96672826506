"""Bad posed data sets (transforms.json, frames.json, images): `nerftwin info` / `train` / `poses`
fail with one line naming the file and what to do, exit 1, and write nothing that looks finished."""

import json

import numpy as np
import pytest
from robust_helpers import TINY_MODEL, assert_clean_error, assert_no_result, posed_folder, run_cli, write_transforms_doc

from nerftwin.io.images import write_image


def doc(root):
    return json.loads((root / "transforms.json").read_text())


def test_transforms_is_not_json(tmp_path):
    data = posed_folder(tmp_path / "data")
    (data / "transforms.json").write_text('{"frames": [ {"file_path": "images/frame_00000.png",')  # cut off
    assert_clean_error(run_cli("info", data), data / "transforms.json", hint="not valid JSON")


def test_transforms_lists_no_frames(tmp_path):
    data = posed_folder(tmp_path / "data")
    write_transforms_doc(data, {**doc(data), "frames": []})
    assert_clean_error(run_cli("info", data), data / "transforms.json", hint="no frames")


def test_transforms_lacks_intrinsics(tmp_path):
    data = posed_folder(tmp_path / "data")
    d = doc(data)
    for key in ("fl_x", "fl_y"):
        d.pop(key)
    write_transforms_doc(data, d)
    assert_clean_error(run_cli("info", data), data / "transforms.json", hint="focal length")


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_transforms_with_non_finite_matrix(tmp_path, bad):
    data = posed_folder(tmp_path / "data")
    d = doc(data)
    d["frames"][1]["transform_matrix"][0][3] = bad
    (data / "transforms.json").write_text(json.dumps(d))  # json writes NaN / Infinity, as numpy users do
    assert_clean_error(run_cli("info", data), data / "transforms.json", hint="NaN or inf")


def test_transforms_with_non_rigid_matrix(tmp_path):
    data = posed_folder(tmp_path / "data")
    d = doc(data)
    d["frames"][2]["transform_matrix"] = (np.diag([2.0, 1.0, 1.0, 1.0])).tolist()  # a scale, not a rotation
    write_transforms_doc(data, d)
    assert_clean_error(run_cli("info", data), data / "transforms.json", "frame 2", hint="not a rigid")


def test_transforms_with_mirroring_matrix(tmp_path):
    data = posed_folder(tmp_path / "data")
    d = doc(data)
    d["frames"][0]["transform_matrix"] = (np.diag([1.0, 1.0, -1.0, 1.0])).tolist()  # det −1
    write_transforms_doc(data, d)
    assert_clean_error(run_cli("info", data), data / "transforms.json", "frame 0", hint="mirroring")


def test_transforms_matrix_of_wrong_shape(tmp_path):
    data = posed_folder(tmp_path / "data")
    d = doc(data)
    d["frames"][0]["transform_matrix"] = [[1, 0, 0], [0, 1, 0]]
    write_transforms_doc(data, d)
    assert_clean_error(run_cli("info", data), data / "transforms.json", hint="4×4")


@pytest.mark.parametrize(
    "key, value",
    [("file_path", "../../../etc/passwd"), ("file_path", "/etc/passwd"), ("mask_path", "../secret_mask.png")],
)
def test_transforms_points_outside_the_data_folder(tmp_path, key, value):
    data = posed_folder(tmp_path / "data")
    write_image(tmp_path / "secret_mask.png", np.ones((6, 8, 3), np.float32))
    d = doc(data)
    d["frames"][1][key] = value
    write_transforms_doc(data, d)
    line = assert_clean_error(run_cli("info", data), value, "transforms.json")
    assert "absolute" in line or "escapes the data folder" in line


def test_transforms_lists_missing_images(tmp_path):
    data = posed_folder(tmp_path / "data")
    (data / "images" / "frame_00001.png").unlink()
    assert_clean_error(run_cli("info", data), data / "images" / "frame_00001.png", hint="--drop-missing")


def test_transforms_with_wrong_value_types(tmp_path):
    data = posed_folder(tmp_path / "data")
    write_transforms_doc(data, {**doc(data), "fl_x": "wide", "w": [8]})
    assert_clean_error(run_cli("info", data), data / "transforms.json")


def train(data, run, *extra):
    tiny = [f"--model-option={k}={v}" for k, v in TINY_MODEL.items()]
    return run_cli(
        "train",
        data,
        "-o",
        run,
        "--model",
        "vanilla",
        "--max-steps",
        "2",
        "--batch-size",
        "8",
        "--device",
        "cpu",
        *tiny,
        *extra,
    )


def test_train_on_images_of_mixed_sizes(tmp_path):
    data = posed_folder(tmp_path / "data")
    write_image(data / "images" / "frame_00002.png", np.full((12, 16, 3), 0.5, np.float32))  # transforms says 8×6
    result = train(data, tmp_path / "run")
    assert_clean_error(result, data / "images" / "frame_00002.png", "16×12")
    assert_no_result(tmp_path / "run", "checkpoint.pt", "config.json")


def test_train_on_a_corrupt_png(tmp_path):
    data = posed_folder(tmp_path / "data")
    good = (data / "images" / "frame_00001.png").read_bytes()
    (data / "images" / "frame_00001.png").write_bytes(good[: len(good) // 2])  # truncated PNG
    result = train(data, tmp_path / "run")
    assert_clean_error(result, data / "images" / "frame_00001.png", hint="replace")
    assert_no_result(tmp_path / "run", "checkpoint.pt", "config.json")


@pytest.mark.parametrize("option, value", [("--downscale", "0"), ("--batch-size", "0"), ("--checkpoint-every", "-5")])
def test_absurd_train_options(tmp_path, option, value):
    data = posed_folder(tmp_path / "data")
    result = train(data, tmp_path / "run", option, value)
    assert_clean_error(result, option.lstrip("-").replace("-", "_"))
    assert_no_result(tmp_path / "run", "checkpoint.pt", "config.json")


def test_frames_json_points_outside_the_data_folder(tmp_path):
    data = posed_folder(tmp_path / "data")
    (data / "transforms.json").unlink()
    write_image(tmp_path / "stolen.png", np.ones((6, 8, 3), np.float32))
    frames = [{"file": f"images/frame_{i:05d}.png", "kept": True} for i in range(3)] + [
        {"file": "../stolen.png", "kept": True}
    ]
    (data / "frames.json").write_text(json.dumps({"source": "x", "frames": frames}))
    result = run_cli("poses", data)
    assert_clean_error(result, "../stolen.png", "frames.json", hint="escapes the data folder")
    assert_no_result(data, "transforms.json", "sparse")


def test_train_and_eval_leave_out_missing_images_with_drop_missing_and_list_them(tmp_path):
    data = posed_folder(tmp_path / "data", n=5, size=(16, 12))
    for k in (1, 3):
        (data / "images" / f"frame_{k:05d}.png").unlink()
    refused = train(data, tmp_path / "refused")
    assert_clean_error(refused, data / "images" / "frame_00001.png", hint="--drop-missing")
    done = train(data, tmp_path / "run", "--drop-missing")
    assert done.code == 0, done.stderr
    said = " ".join((done.stdout + done.stderr).split())
    assert "left out 2 frames whose image is missing: frame_00001.png, frame_00003.png" in said
    from nerftwin.train.checkpoint import load_checkpoint

    assert len(load_checkpoint(tmp_path / "run").cameras) == 3
    evaluated = run_cli(
        "eval", tmp_path / "run", "--split", "train", "--drop-missing", "--no-images", "--device", "cpu"
    )
    assert evaluated.code == 0, evaluated.stderr
    assert "left out 2 frames" in " ".join((evaluated.stdout + evaluated.stderr).split())
