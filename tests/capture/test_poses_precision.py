"""Split-half bundle adjustment (``capture.precision``) and the ``precision`` check of the verification."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from nerftwin.capture.pose_math import opencv_w2c_to_opengl_c2w, pose_errors
from nerftwin.capture.precision import SplitHalf, split_half
from nerftwin.capture.verify import VerifyConfig, precision_check, verdict_of

SIZE, FOCAL = 320, 300.0


def _ring(n_cameras: int) -> np.ndarray:
    """(N, 4, 4) world-to-camera poses (OpenCV axes) on a ring of radius 3 at height 1, each looking at the origin."""
    poses = []
    for angle in np.linspace(0.0, 2.0 * np.pi, n_cameras, endpoint=False):
        centre = np.array([3.0 * np.cos(angle), 3.0 * np.sin(angle), 1.0])
        forward = -centre / np.linalg.norm(centre)
        right = np.cross(forward, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        down = np.cross(forward, right)
        rotation = np.stack([right, down, forward])  # rows: the camera's axes in the world
        w2c = np.eye(4)
        w2c[:3, :3], w2c[:3, 3] = rotation, -rotation @ centre
        poses.append(w2c)
    return np.array(poses)


def write_model(folder, n_cameras: int = 10, n_points: int = 400, noise_px: float = 0.0, seed: int = 0) -> np.ndarray:
    """A COLMAP text model of ``n_points`` points in [−1, 1]³ seen by a camera ring, observations off their true
    projections by Gaussian noise of ``noise_px``; returns the true world-to-camera poses (N, 4, 4)."""
    rng = np.random.default_rng(seed)
    w2c = _ring(n_cameras)
    points = rng.uniform(-1.0, 1.0, (n_points, 3))
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "cameras.txt").write_text(f"1 SIMPLE_RADIAL {SIZE} {SIZE} {FOCAL} {SIZE / 2} {SIZE / 2} 0\n")
    tracks: list[list[tuple[int, int]]] = [[] for _ in points]
    lines = []
    for k, pose in enumerate(w2c):
        cam = points @ pose[:3, :3].T + pose[:3, 3]
        uv = FOCAL * cam[:, :2] / cam[:, 2:] + SIZE / 2 + rng.normal(0.0, noise_px, (len(points), 2))
        qx, qy, qz, qw = Rotation.from_matrix(pose[:3, :3]).as_quat()
        tx, ty, tz = pose[:3, 3]
        lines.append(f"{k + 1} {qw} {qx} {qy} {qz} {tx} {ty} {tz} 1 view_{k:02d}.png")
        lines.append(" ".join(f"{u} {v} {p + 1}" for p, (u, v) in enumerate(uv)))
        for p in range(len(points)):
            tracks[p].append((k + 1, p))
    (folder / "images.txt").write_text("\n".join(lines) + "\n")
    rows = [
        f"{p + 1} {x} {y} {z} 128 128 128 0.5 " + " ".join(f"{i} {j}" for i, j in tracks[p])
        for p, (x, y, z) in enumerate(points)
    ]
    (folder / "points3D.txt").write_text("\n".join(rows) + "\n")
    return w2c


def test_exact_observations_put_both_halves_on_the_same_cameras(tmp_path):
    write_model(tmp_path / "model", noise_px=0.0)
    split = split_half(tmp_path / "model")
    assert split is not None and split.n_points == 400 and split.splits.shape == (5, 2)
    assert split.rotation_deg < 1e-3
    assert split.centre_rel < 1e-5


def test_the_halves_disagree_by_about_twice_the_models_own_error(tmp_path):
    """The reference: the whole model's cameras, bundle-adjusted, against the true ones (which the split never sees)."""
    import pycolmap

    truth = write_model(tmp_path / "model", n_cameras=8, n_points=60, noise_px=2.0, seed=3)
    whole = pycolmap.Reconstruction(str(tmp_path / "model"))
    options = pycolmap.BundleAdjustmentOptions()
    options.print_summary = False
    pycolmap.bundle_adjustment(whole, options)
    ids = sorted(whole.reg_image_ids())
    w2c = np.tile(np.eye(4), (len(ids), 1, 1))
    for k, i in enumerate(ids):
        w2c[k, :3] = whole.images[i].cam_from_world().matrix()
    own = pose_errors(opencv_w2c_to_opengl_c2w(w2c), opencv_w2c_to_opengl_c2w(truth)).summary()["median_rotation_deg"]
    split = split_half(tmp_path / "model", splits=5)
    assert own > 0.02  # the noise does move the cameras
    assert own < split.rotation_deg < 4.0 * own
    # and it grows with the noise: a quarter of it gives about a quarter of the disagreement
    write_model(tmp_path / "quiet", n_cameras=8, n_points=60, noise_px=0.5, seed=3)
    quiet = split_half(tmp_path / "quiet", splits=5)
    assert 0.1 < quiet.rotation_deg / split.rotation_deg < 0.5


def test_too_few_points_or_no_model_gives_no_split(tmp_path):
    write_model(tmp_path / "few", n_points=30)
    assert split_half(tmp_path / "few") is None
    (tmp_path / "empty").mkdir()
    assert split_half(tmp_path / "empty") is None


def _split(rotation: float, centre: float) -> SplitHalf:
    return SplitHalf(rotation, centre, np.array([[rotation, centre]]), 500, 0.1)


@pytest.mark.parametrize(
    ("rotation", "centre", "passed"),
    [(0.4, 0.005, True), (1.0, 0.02, True), (1.3, 0.005, False), (0.4, 0.025, False)],
)
def test_precision_check_holds_the_halves_to_both_limits(rotation, centre, passed):
    config = VerifyConfig(precision_max_deg=1.0, precision_max_centre=0.02)
    check = precision_check(_split(rotation, centre), config)
    assert check.passed is passed and not check.skipped
    assert check.value == rotation and check.limit == 1.0
    assert ("loose" in check.message) is (not passed)


def test_loose_cameras_make_a_model_suspect_not_failed():
    loose = precision_check(_split(2.0, 0.01))
    assert verdict_of([loose])[0] == "suspect"
    assert verdict_of([precision_check(_split(0.3, 0.01))])[0] == "ok"
    skipped = precision_check(None)
    assert skipped.skipped and skipped.passed
