"""The focal length SfM starts from (``capture.focal``): found from fundamental matrices built by hand from known
cameras where the views fix it, refused where they cannot (axes meeting in one point), written into a database."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from nerftwin.capture.focal import (
    MIN_PAIRS,
    alternative_focal_start,
    apply_focal_start,
    check_given_focal,
    essential_costs,
    estimate_focal_start,
    focal_from_fundamentals,
    focal_from_homographies,
    given_focal_start,
    rotation_costs,
)
from nerftwin.errors import InputError

pytestmark = pytest.mark.slow(20)
WIDTH, HEIGHT = 320, 240


def intrinsics(focal: float) -> np.ndarray:
    return np.array([[focal, 0.0, WIDTH / 2.0], [0.0, focal, HEIGHT / 2.0], [0.0, 0.0, 1.0]])


def look_at(centre: np.ndarray, target: np.ndarray) -> np.ndarray:
    """World-to-camera rotation of a camera at ``centre`` looking at ``target`` (OpenCV axes, z up in the world)."""
    forward = (target - centre) / np.linalg.norm(target - centre)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    return np.stack([right, np.cross(forward, right), forward])


def fundamental(k: np.ndarray, first: tuple, second: tuple) -> np.ndarray:
    """F with x₂ᵀ F x₁ = 0 for pixels of one camera ``k`` at (rotation, centre) ``first`` and ``second``."""
    (r1, c1), (r2, c2) = first, second
    rotation, t = r2 @ r1.T, r2 @ (c1 - c2)
    cross = np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]])
    inverse = np.linalg.inv(k)
    return inverse.T @ cross @ rotation @ inverse


def estimated_fundamental(k: np.ndarray, first: tuple, second: tuple, rng, noise_px: float = 0.5) -> np.ndarray | None:
    """F as a matcher finds it: OpenCV's 8-point fit to ≤ 300 points both views see, with ``noise_px`` pixel noise
    (None when they share fewer than 50: a pair no matcher would verify)."""
    import cv2

    r1, c1 = first
    rays = np.linalg.inv(k) @ np.stack([rng.uniform(0, WIDTH, 20000), rng.uniform(0, HEIGHT, 20000), np.ones(20000)])
    points = c1 + (rays * rng.uniform(1.2, 2.8, 20000)).T @ r1  # in the first view's frustum, 1.2–2.8 m deep
    pixels = []
    for rotation, centre in (first, second):
        camera = (points - centre) @ rotation.T
        projected = camera @ k.T
        pixels.append(projected[:, :2] / projected[:, 2:])
        in_front = camera[:, 2] > 0.1
        pixels[-1][~in_front] = np.nan
    seen = np.all(np.isfinite(pixels[0]) & np.isfinite(pixels[1]), axis=1)
    for view in pixels:
        seen &= np.all((view >= 0) & (view < [WIDTH, HEIGHT]), axis=1)
    one, two = (p[seen][:300] + rng.normal(0.0, noise_px, p[seen][:300].shape) for p in pixels)
    if len(one) < 50:
        return None
    f, _ = cv2.findFundamentalMat(one, two, cv2.FM_8POINT)
    return f


def neighbour_pairs(views: list[tuple], k: np.ndarray, reach: int, rng) -> np.ndarray:
    """(P, 3, 3) fundamental matrices of each view with its next ``reach`` views (those that share points)."""
    found = (
        estimated_fundamental(k, views[i], views[j], rng)
        for i in range(len(views))
        for j in range(i + 1, min(i + 1 + reach, len(views)))
    )
    return np.array([f for f in found if f is not None])


def general_views(rng, n: int, jitter: float) -> list[tuple]:
    """``n`` cameras around a 2 m circle at random heights, each looking at its own point near the centre (spread
    ``jitter`` m): their optical axes miss each other, so F fixes the focal length."""
    views = []
    for a in np.linspace(0.0, 2.0 * np.pi, n, endpoint=False):
        centre = np.array([2.0 * np.cos(a), 2.0 * np.sin(a), rng.uniform(0.0, 1.5)])
        views.append((look_at(centre, rng.normal(0.0, jitter, 3)), centre))
    return views


def test_an_essential_matrix_costs_nothing_at_the_true_focal_length_only():
    k = intrinsics(250.0)
    first = (np.eye(3), np.zeros(3))
    second = (look_at(np.array([0.3, 0.1, 0.05]), np.array([0.0, 0.0, 3.0]) + [0.1, 0, 0]), np.array([0.3, 0.1, 0.05]))
    f = fundamental(k, first, second)
    costs = essential_costs(f[None], np.array([150.0, 250.0, 400.0]), (WIDTH / 2.0, HEIGHT / 2.0))[:, 0]
    assert costs[1] < 1e-9 and costs[0] > 1e-3 and costs[2] > 1e-3


@pytest.mark.parametrize("focal", [0.4 * WIDTH, 0.8 * WIDTH, 1.4 * WIDTH])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_views_at_general_places_give_the_focal_length(focal, seed):
    rng = np.random.default_rng(seed)
    views = general_views(rng, 24, 0.5)
    start = focal_from_fundamentals(neighbour_pairs(views, intrinsics(focal), 2, rng), WIDTH, HEIGHT)
    assert start.source == "two-view geometry" and start.reason is None
    assert start.focal_px == pytest.approx(focal, rel=0.01) and start.size == (WIDTH, HEIGHT)


def test_a_walk_through_looking_out_with_changing_pitch_gives_the_focal_length():
    """The room walk-through of the pose benchmark: a 0.5 m circle, looking out, the pitch going up and down."""
    rng = np.random.default_rng(5)
    views = []
    for k, a in enumerate(np.linspace(0.0, 2.0 * np.pi, 40, endpoint=False)):
        centre = np.array([0.5 * np.cos(a), 0.5 * np.sin(a), 1.45])
        pitch = np.deg2rad(-18.0 + 10.0 * np.cos(4.0 * np.pi * k / 40))
        ahead = centre + np.array([np.cos(a) * np.cos(pitch), np.sin(a) * np.cos(pitch), np.sin(pitch)])
        views.append((look_at(centre, ahead), centre))
    start = focal_from_fundamentals(neighbour_pairs(views, intrinsics(208.5), 2, rng), WIDTH, HEIGHT)
    assert start.focal_px == pytest.approx(208.5, rel=0.01)


def test_an_orbit_whose_axes_meet_keeps_colmaps_start():
    """Every camera looks at one point: the focal length is not fixed by F (Bougnoux's degeneracy)."""
    rng = np.random.default_rng(3)
    views = []
    for a in np.linspace(0.0, 2.0 * np.pi, 12, endpoint=False):
        centre = np.array([2.0 * np.cos(a), 2.0 * np.sin(a), 0.8])
        views.append((look_at(centre, np.zeros(3)), centre))
    start = focal_from_fundamentals(neighbour_pairs(views, intrinsics(250.0), 3, rng), WIDTH, HEIGHT)
    assert start.focal_px is None and start.source == "colmap default" and start.reason


def test_a_flat_ring_looking_out_keeps_colmaps_start():
    """Axes in one plane through one point (a level ring looking out): degenerate too, however well the pairs agree."""
    rng = np.random.default_rng(4)
    views = []
    for a in np.linspace(0.0, 2.0 * np.pi, 40, endpoint=False):
        centre = np.array([0.5 * np.cos(a), 0.5 * np.sin(a), 0.0])
        views.append((look_at(centre, 10.0 * centre), centre))
    start = focal_from_fundamentals(neighbour_pairs(views, intrinsics(250.0), 2, rng), WIDTH, HEIGHT)
    assert start.focal_px is None and "flat" in start.reason


def test_too_few_pairs_say_so():
    start = focal_from_fundamentals(np.tile(np.eye(3), (MIN_PAIRS - 1, 1, 1)), WIDTH, HEIGHT)
    assert start.focal_px is None and start.n_pairs == MIN_PAIRS - 1 and f"{MIN_PAIRS} needed" in start.reason


def _database(path, fundamentals, prior: bool = False, homographies=()):
    """A COLMAP database of one 320×240 camera (focal 384 px), 40 images, a general pair (k, k + 1) per F, a
    planar-or-panoramic pair (k, k + 20) per homography and one more planar pair of the identity."""
    import pycolmap

    configs = pycolmap.TwoViewGeometryConfiguration
    with pycolmap.Database.open(str(path)) as db:
        camera = pycolmap.Camera.create_from_model_id(0, pycolmap.CameraModelId.SIMPLE_RADIAL, 384.0, WIDTH, HEIGHT)
        camera.has_prior_focal_length = prior
        camera_id = db.write_camera(camera)
        ids = [db.write_image(pycolmap.Image(name=f"{k:03d}.png", camera_id=camera_id)) for k in range(40)]
        pairs = [(k, k + 1, configs.UNCALIBRATED, "F", f) for k, f in enumerate(fundamentals)]
        pairs += [(k, k + 20, configs.PLANAR_OR_PANORAMIC, "H", h) for k, h in enumerate(homographies)]
        pairs.append((0, 30, configs.PLANAR_OR_PANORAMIC, "H", np.eye(3)))  # no general F: left out of the F's
        for first, second, config, name, matrix in pairs:
            geometry = pycolmap.TwoViewGeometry()
            geometry.config = config
            setattr(geometry, name, matrix)
            geometry.inlier_matches = np.zeros((20, 2), dtype=np.uint32)
            db.write_two_view_geometry(ids[first], ids[second], geometry)


def test_the_database_camera_starts_from_the_focal_length_found(tmp_path):
    import pycolmap

    views = general_views(np.random.default_rng(7), 13, 0.7)
    fundamentals = np.array([fundamental(intrinsics(200.0), views[k], views[k + 1]) for k in range(12)])
    _database(tmp_path / "db.db", fundamentals)
    start = estimate_focal_start(tmp_path / "db.db")
    assert start.n_pairs == 12 and start.focal_px == pytest.approx(200.0, rel=0.01)
    assert apply_focal_start(tmp_path / "db.db", start) == 1
    with pycolmap.Database.open(str(tmp_path / "db.db")) as db:
        (camera,) = db.read_all_cameras()
    assert camera.params[0] == pytest.approx(start.focal_px) and list(camera.params[1:]) == [WIDTH / 2, HEIGHT / 2, 0]
    assert not camera.has_prior_focal_length  # still refined by the mapper
    assert start.to_json()["source"] == "two-view geometry" and "from 12 image pairs" in start.phrase()


def test_a_camera_with_a_focal_length_of_its_own_is_left_alone(tmp_path):
    import pycolmap

    _database(tmp_path / "db.db", np.tile(np.eye(3), (12, 1, 1)), prior=True)
    start = estimate_focal_start(tmp_path / "db.db")
    assert start.source == "exif" and start.focal_px is None
    assert apply_focal_start(tmp_path / "db.db", start) == 0
    with pycolmap.Database.open(str(tmp_path / "db.db")) as db:
        assert db.read_all_cameras()[0].params[0] == 384.0


def rotation_homography(k: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """H = K R K⁻¹: the pixel map between two views of a camera turning in place."""
    return k @ rotation @ np.linalg.inv(k)


def test_homographies_of_a_camera_turning_in_place_give_its_focal_length():
    from scipy.spatial.transform import Rotation

    k = intrinsics(150.0)
    turns = Rotation.from_rotvec(np.random.default_rng(2).normal(0.0, 0.15, (12, 3))).as_matrix()
    homographies = np.array([rotation_homography(k, r) for r in turns])
    costs = rotation_costs(homographies, np.array([100.0, 150.0, 220.0]), (WIDTH / 2.0, HEIGHT / 2.0))
    assert np.all(costs[1] < 1e-9) and np.all(costs[[0, 2]] > 1e-4)
    assert focal_from_homographies(homographies, WIDTH, HEIGHT) == pytest.approx(150.0, rel=0.01)
    assert focal_from_homographies(homographies[: MIN_PAIRS - 1], WIDTH, HEIGHT) is None


def test_the_focal_attempt_starts_from_the_other_source(tmp_path):
    """After a start from the pairs: COLMAP's 1.2 × the longest side; after COLMAP's: the homographies' focal length."""
    from scipy.spatial.transform import Rotation

    views = general_views(np.random.default_rng(7), 13, 0.7)
    fundamentals = np.array([fundamental(intrinsics(200.0), views[k], views[k + 1]) for k in range(12)])
    _database(tmp_path / "general.db", fundamentals)
    used = estimate_focal_start(tmp_path / "general.db")
    other = alternative_focal_start(tmp_path / "general.db", used)
    assert used.source == "two-view geometry" and other.source == "colmap default"
    assert other.focal_px == pytest.approx(1.2 * WIDTH)

    turns = Rotation.from_rotvec(np.random.default_rng(8).normal(0.0, 0.15, (12, 3))).as_matrix()
    _database(tmp_path / "turning.db", [], homographies=[rotation_homography(intrinsics(150.0), r) for r in turns])
    used = estimate_focal_start(tmp_path / "turning.db")
    assert used.focal_px is None and used.reason == "no general image pair"
    other = alternative_focal_start(tmp_path / "turning.db", used)  # 12 turns and the identity pair
    assert other.source == "homographies" and other.n_pairs == 13 and other.focal_px == pytest.approx(150.0, rel=0.01)
    _database(tmp_path / "near.db", [], homographies=[rotation_homography(intrinsics(1.25 * WIDTH), r) for r in turns])
    assert alternative_focal_start(tmp_path / "near.db", estimate_focal_start(tmp_path / "near.db")) is None  # < 15 %


def test_a_given_focal_length_is_written_as_a_prior(tmp_path):
    import pycolmap

    _database(tmp_path / "db.db", np.tile(np.eye(3), (12, 1, 1)))
    start = given_focal_start(tmp_path / "db.db", fov_deg=90.0)
    assert start.source == "given" and start.focal_px == pytest.approx(WIDTH / 2.0)  # 90°: half the width
    with pycolmap.Database.open(str(tmp_path / "db.db")) as db:
        (camera,) = db.read_all_cameras()
    assert camera.params[0] == pytest.approx(WIDTH / 2.0) and camera.has_prior_focal_length
    assert alternative_focal_start(tmp_path / "db.db", start) is None  # the user's value is not second-guessed
    assert given_focal_start(tmp_path / "db.db", focal_px=250.0).focal_px == 250.0
    for focal_px, fov_deg, words in ((None, None, "one of them"), (200.0, 60.0, "not both"), (-1.0, None, "positive")):
        with pytest.raises(InputError, match=words):
            given_focal_start(tmp_path / "db.db", focal_px, fov_deg)
    with pytest.raises(InputError, match="between 0 and 180"):
        check_given_focal(None, 180.0)


def _matched_pair_gaps(database, names: list[str]) -> list[int]:
    """How far apart in ``names`` (name order) the two images of each verified pair between them are."""
    import pycolmap

    with pycolmap.Database.open(str(database)) as db:
        name_of = {image.image_id: image.name for image in db.read_all_images()}
        pair_ids, geometries = db.read_two_view_geometries()
    where = {name: k for k, name in enumerate(names)}
    gaps = []
    for pair_id, geometry in zip(pair_ids, geometries):
        a, b = (name_of[int(i)] for i in pycolmap.pair_id_to_image_pair(pair_id))
        if a in where and b in where and len(geometry.inlier_matches):
            gaps.append(abs(where[a] - where[b]))
    return gaps


def test_poses_takes_the_field_of_view_for_sfm(tmp_path):
    """`nerftwin poses DATA --fov-deg` starts SfM from it (recorded as given); an existing model refuses it."""
    from robust_helpers import assert_clean_error, run_cli

    from nerftwin.synthetic import write_synthetic

    write_synthetic("tabletop", tmp_path / "truth", size=128, views=24, texture=True, supersample=1)
    shutil.copytree(tmp_path / "truth" / "images", tmp_path / "data" / "images")
    done = run_cli("poses", tmp_path / "data", "--fov-deg", "50", "--max-features", "2048")
    assert done.code == 0, done.stderr
    meta = json.loads((tmp_path / "data" / "transforms.json").read_text())
    start = meta["nerftwin_poses"]["focal_start"]
    assert start["source"] == "given" and start["focal_px"] == pytest.approx(64.0 / np.tan(np.deg2rad(25.0)), 1e-3)
    assert meta["fl_x"] == pytest.approx(start["focal_px"], rel=0.03)  # refined, close to the true 50° lens
    assert "as given" in " ".join(done.stdout.split())
    # a photo set has no filming order: its loop check takes every matched pair, the name neighbours too
    loop = next(c for c in meta["nerftwin_poses"]["checks"] if c["name"] == "loop_closure")
    registered = sorted(Path(f["file_path"]).name for f in meta["frames"])
    gaps = _matched_pair_gaps(tmp_path / "data" / "sparse" / "database.db", registered)
    far = sum(gap > 10 for gap in gaps)  # what a sequence window of 10 would leave
    assert loop["passed"] and loop["details"]["n_pairs"] > far and min(gaps) <= 10
    refused = run_cli(
        "poses", tmp_path / "data", "--skip-sfm", "--colmap-model", tmp_path / "data" / "sparse", "--focal-px", "100"
    )
    assert_clean_error(refused, "--focal-px")
    both = run_cli("poses", tmp_path / "data", "--focal-px", "100", "--fov-deg", "50")
    assert_clean_error(both, "not both")
