import numpy as np
import pytest

from nerftwin.errors import FormatError
from nerftwin.io.images import write_image
from nerftwin.io.llff import llff_to_opengl, read_llff


def test_llff_axes_hand_computed():
    # LLFF columns are (down, right, back): a camera whose down is world -z and right is world +x
    # has OpenGL columns right = +x, up = +z, back = its back column.
    down, right, back, t = [0, 0, -1], [1, 0, 0], [0, -1, 0], [1, 2, 3]
    pose = np.array([down, right, back, t], dtype=float).T[None]
    c2w = llff_to_opengl(pose)[0]
    np.testing.assert_allclose(c2w[:, 0], right)
    np.testing.assert_allclose(c2w[:, 1], [0, 0, 1])
    np.testing.assert_allclose(c2w[:, 2], back)
    np.testing.assert_allclose(c2w[:, 3], t)


def test_read_llff_scales_intrinsics_to_the_image_folder(tmp_path):
    n = 3
    rows = []
    for i in range(n):
        mat = np.zeros((3, 5))
        mat[:, :3] = np.array([[0, 1, 0], [-1, 0, 0], [0, 0, 1]])  # down = -y... any rotation
        mat[:, 3] = [i, 0, 0]
        mat[:, 4] = [240, 320, 300]  # H, W, focal at full size
        rows.append(np.concatenate([mat.ravel(), [1.0, 10.0]]))
    np.save(tmp_path / "poses_bounds.npy", np.array(rows))
    for i in range(n):
        write_image(tmp_path / "images_4" / f"im{i}.png", np.zeros((60, 80, 3)))
    data = read_llff(tmp_path)
    assert data.image_folder.name == "images_4"
    np.testing.assert_allclose(data.cameras.fx, 75.0)  # 300 / 4
    np.testing.assert_allclose(data.cameras.cx, 40.0)
    np.testing.assert_allclose(data.bounds, [[1, 10]] * 3)
    np.testing.assert_allclose(data.cameras.centers[:, 0], [0, 1, 2])


def test_read_llff_errors(tmp_path):
    np.save(tmp_path / "poses_bounds.npy", np.zeros((2, 15)))
    with pytest.raises(FormatError, match="17"):
        read_llff(tmp_path)
    np.save(tmp_path / "poses_bounds.npy", np.ones((2, 17)))
    with pytest.raises(FormatError, match="image folder"):
        read_llff(tmp_path)
