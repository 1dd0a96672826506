"""How the trainer finds the scene (train.bounds): the order of the evidence, the visual hull and the
coarse pass on synthetic captures written without a box (their true extent is known), the grid
resolution worked by hand, and what a run records."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from nerftwin.cameras import Cameras
from nerftwin.io.images import read_image
from nerftwin.scene.dataset import load_dataset
from nerftwin.synthetic.formats import write_capture
from nerftwin.train.bounds import (
    POINTS_PER_FOOTPRINT,
    RESOLUTION_MIN,
    backdrop_silhouettes,
    coarse_pass,
    find_bounds,
    grid_resolution,
    ndc_resolution,
    seen_by_views,
)


@pytest.fixture(scope="module")
def blender_object(tmp_path_factory: pytest.TempPathFactory):
    """The object scene in plain Blender format (RGBA, no scene box), 40 px, 24 views."""
    folder = tmp_path_factory.mktemp("blender_object")
    return write_capture("object", folder, fmt="blender", size=40, views=24, supersample=1)


def _holds(box: np.ndarray, extent: np.ndarray, slack: float) -> bool:
    return bool(np.all(box[0] <= extent[0] + slack) and np.all(box[1] >= extent[1] - slack))


def test_blender_without_a_box_is_bounded_by_its_visual_hull(blender_object) -> None:
    dataset = load_dataset(blender_object.root)
    assert dataset.scene_box_is_loose  # Blender's ±1.5 cube is the format's, not the scene's
    choice = find_bounds(dataset)  # no coarse pass: the hull alone
    assert choice.method == "visual_hull" and choice.layout == "inward"
    extent = blender_object.extent
    size = extent[1] - extent[0]
    assert _holds(choice.box, extent, 0.02 * size.max())
    # slack on each side: BOX_MARGIN (3 % of the length, 1.6 cm), a refined hull voxel (~1.3 cm) and the
    # pixel of tolerance (1.8 cm at 1 m in these 40-pixel views): 4.7 cm, 11 % of the length; not a 3 m cube
    slack = 0.12 * size.max()
    assert np.all(extent[0] - choice.box[0] < slack) and np.all(choice.box[1] - extent[1] < slack)


def test_given_and_data_set_boxes_come_first(blender_object, tmp_path) -> None:
    dataset = load_dataset(blender_object.root)
    given = np.array([[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]])
    choice = find_bounds(dataset, given=given)
    assert choice.method == "given" and np.array_equal(choice.box, given)
    tight = write_capture("object", tmp_path / "ns", fmt="nerfstudio", size=24, views=8, supersample=1)
    meta = json.loads((tight.root / "transforms.json").read_text())
    meta["scene_box"] = {"min": [-0.3, -0.3, -0.3], "max": [0.3, 0.3, 0.3]}
    (tight.root / "transforms.json").write_text(json.dumps(meta))
    choice = find_bounds(load_dataset(tight.root))
    assert choice.method == "data_set"
    np.testing.assert_allclose(choice.box, [[-0.3] * 3, [0.3] * 3])


def test_forward_llff_without_a_backdrop_keeps_its_depth_bounds(tmp_path) -> None:
    """Forward-facing views of a scene reaching to the horizon (no uniform backdrop): NDC between the depth bounds."""
    from nerftwin.io.images import write_image

    capture = write_capture("object", tmp_path / "llff", fmt="llff", layout="forward", size=24, views=8, supersample=1)
    rng = np.random.default_rng(0)
    for path in sorted((capture.root / "images").glob("*.png")):  # a busy world all around the object
        write_image(path, rng.uniform(0, 1, (24, 24, 3)).astype(np.float32))
    choice = find_bounds(load_dataset(capture.root))
    assert (choice.method, choice.layout, choice.box) == ("near_far", "forward", None)


def test_forward_llff_of_an_object_on_a_backdrop_is_searched_like_one(tmp_path) -> None:
    capture = write_capture("object", tmp_path / "llff", fmt="llff", layout="forward", size=32, views=12, supersample=1)
    choice = find_bounds(load_dataset(capture.root))  # the hull of the white backdrop's silhouettes (no coarse pass)
    assert (choice.method, choice.layout) == ("visual_hull", "forward")
    size = capture.extent[1] - capture.extent[0]
    assert _holds(choice.box, capture.extent, 0.05 * size.max())


def test_forward_views_without_depth_bounds_of_an_object_on_a_backdrop_are_searched_like_one(tmp_path) -> None:
    """nerfstudio files carry no near/far: the region is the cube around where the optical axes meet."""
    capture = write_capture(
        "object", tmp_path / "ns", fmt="nerfstudio", layout="forward", size=32, views=12, supersample=1
    )
    dataset = load_dataset(capture.root)
    assert dataset.near_far is None and dataset.scene_box is None
    choice = find_bounds(dataset)
    assert (choice.method, choice.layout) == ("visual_hull", "forward")
    size = capture.extent[1] - capture.extent[0]
    assert _holds(choice.box, capture.extent, 0.05 * size.max())
    assert np.all(choice.box[1] - choice.box[0] < 3.0 * size.max())  # not the region (3 camera distances)


def test_forward_views_without_depth_bounds_that_do_not_converge_stay_unbounded(tmp_path) -> None:
    """Parallel optical axes (a scan along a wall) meet nowhere in front: no region to search, contracted."""
    capture = write_capture(
        "object", tmp_path / "ns", fmt="nerfstudio", layout="forward", size=32, views=12, supersample=1
    )
    meta = json.loads((capture.root / "transforms.json").read_text())
    first = np.asarray(meta["frames"][0]["transform_matrix"], dtype=np.float64)
    for k, frame in enumerate(meta["frames"]):
        pose = first.copy()
        pose[:3, 3] += first[:3, 0] * 0.05 * k  # the first camera's orientation, moved along its x axis
        frame["transform_matrix"] = pose.tolist()
    (capture.root / "transforms.json").write_text(json.dumps(meta))
    choice = find_bounds(load_dataset(capture.root))
    assert (choice.method, choice.layout, choice.box) == ("cameras", "forward", None)


@pytest.mark.slow(20)
def test_coarse_pass_finds_an_opaque_object(tmp_path) -> None:
    """Opaque images on a uniform white backdrop (nerfstudio format, no box): the coarse pass alone."""
    capture = write_capture("object", tmp_path / "opaque", fmt="nerfstudio", size=40, views=24, supersample=1)
    dataset = load_dataset(capture.root)
    from nerftwin.scene.bounds import loose_region

    region = loose_region(dataset.cameras)
    box = coarse_pass(dataset, region, "loss", "white", torch.device("cpu")).box
    assert box is not None
    extent = capture.extent
    size = extent[1] - extent[0]
    spacing = (region[1] - region[0]).max() / 31  # the coarse grid's spacing
    assert _holds(box, extent, spacing)  # within a coarse voxel of holding the object
    assert np.all((box[1] - box[0]) < size + 4 * spacing)  # and no more than two voxels each side larger
    assert (box[1] - box[0]).max() < 0.5 * (region[1] - region[0]).max()


@pytest.mark.slow(30)
def test_a_second_coarse_pass_starts_from_the_first_ones_field(tmp_path) -> None:
    """The second pass searches the first one's box with a finer grid, starting from the first one's field: before
    any step of its own it already renders the object (a pass from scratch renders nothing), and after its
    ``COARSE_REFINE_STEPS`` its box holds the object within one of its grid spacings."""
    from nerftwin.scene.bounds import loose_region
    from nerftwin.train.bounds import CoarseSearch

    capture = write_capture("object", tmp_path / "opaque", fmt="nerfstudio", size=40, views=24, supersample=1)
    dataset = load_dataset(capture.root)
    search = CoarseSearch(dataset, "loss", "white", torch.device("cpu"))
    first = search(loose_region(dataset.cameras))
    assert first is not None
    searched = first + np.array([[-0.05], [0.05]])  # a finer grid over the first box and a margin
    second = search(searched)
    assert len(search.passes) == 2 and second is not None
    spacing = (searched[1] - searched[0]).max() / 31
    extent, size = capture.extent, capture.extent[1] - capture.extent[0]
    assert _holds(second, extent, spacing) and np.all((second[1] - second[0]) < size + 4 * spacing)
    device = torch.device("cpu")
    started = coarse_pass(dataset, searched, "loss", "white", device, start=search.passes[0], steps=0).box
    assert started is not None and _holds(started, extent, spacing)
    assert coarse_pass(dataset, searched, "loss", "white", device, steps=0).box is None


@pytest.mark.slow(30)
def test_the_coarse_box_holds_a_tabletop_floor_to_its_rim(tmp_path) -> None:
    """The floor of a tabletop reaches past the ring of cameras: its rim is seen by few views at grazing
    angles, and ends few of the coarse pass's rays (under 1 % per side). The box found must still hold
    every surface the training views see, or the field paints the rim on the box's faces."""
    from nerftwin.evaluate.visibility import visible_mask
    from nerftwin.io.ply import read_ply
    from nerftwin.train.bounds import CoarseSearch

    capture = write_capture("tabletop", tmp_path / "tab", fmt="blender", size=64, views=30, texture=True, supersample=1)
    dataset = load_dataset(capture.root)
    train = dataset.split("train")
    truth = read_ply(capture.root / "gt" / "points.ply").xyz.astype(np.float64)
    depth = np.load(capture.root / "gt" / "depth.npz")["depth"][train]
    seen = truth[visible_mask(truth, dataset.cameras[train], depth)]
    extent = np.stack([seen.min(axis=0), seen.max(axis=0)])  # the floor to ±0.6 m, the wall's foot

    choice = find_bounds(dataset, coarse=CoarseSearch(dataset, "loss", "white", torch.device("cpu")))
    assert choice.method == "coarse_pass"
    size = extent[1] - extent[0]
    assert _holds(choice.box, extent, 0.01 * size.max())  # within 1.2 cm of the rim on every side
    assert np.all(choice.box[1] - choice.box[0] < 1.5 * size.max())  # and not the loose region (2.9 m)


def test_seen_by_views_by_hand() -> None:
    points = np.array(
        [
            [0.0, 0.0, 0.0],  # a surface: views 0, 1 and 2 within 0.1 of one another
            [0.05, 0.0, 0.0],
            [0.0, 0.09, 0.09],  # 0.09 from the first on two axes: within 0.1 per axis
            [5.0, 5.0, 5.0],  # a floater: three ends of view 7
            [5.01, 5.0, 5.0],
            [5.0, 5.02, 5.0],
            [0.14, 0.0, 0.0],  # view 3: within 0.1 of the second only (views 1, 3)
        ]
    )
    views = np.array([0, 1, 2, 7, 7, 7, 3])
    got = seen_by_views(points, views, 0.1, 3)
    assert got.tolist() == [True, True, True, False, False, False, False]
    # the second point sees views 0, 1, 2 and 3 within 0.1; the last sees 1 and 3
    assert seen_by_views(points, views, 0.1, 4).tolist() == [False, True, False, False, False, False, False]
    assert seen_by_views(np.zeros((0, 3)), np.zeros(0, int), 0.1, 3).shape == (0,)


def _seen_by_views_reference(points: np.ndarray, views: np.ndarray, radius: float, need: int) -> np.ndarray:
    """Every neighbour within ``radius`` (per axis) listed, its distinct views counted: the slow, obvious rule."""
    from scipy.spatial import cKDTree

    near = cKDTree(points).query_ball_point(points, radius, p=np.inf)
    return np.array([len(np.unique(views[n])) >= need for n in near], dtype=bool)


def test_seen_by_views_matches_listing_every_neighbour() -> None:
    rng = np.random.default_rng(3)
    points = np.round(rng.uniform(0, 1, (3000, 3)), 2)  # on a 0.01 lattice: many neighbours 0.005 inside the radius
    views = rng.integers(0, 40, len(points))
    for radius, need in ((0.055, 3), (0.035, 2), (0.105, 12)):
        got = seen_by_views(points, views, radius, need)
        want = _seen_by_views_reference(points, views, radius, need)
        assert 0.05 < want.mean() < 0.95  # the case splits the points
        np.testing.assert_array_equal(got, want)


def test_the_coarse_pass_backdrop_is_the_flat_sky_not_the_textured_floor(tmp_path) -> None:
    """Border pixels: a textured green floor (most of them) under a flat grey sky. The median is the floor's
    colour; the backdrop the coarse pass starts from is the sky's."""
    from nerftwin.io.images import write_image
    from nerftwin.render.frame import make_frame
    from nerftwin.scene.bounds import loose_region
    from nerftwin.train.rays import build_ray_pool
    from nerftwin.train.step import backdrop_colour, border_colour

    capture = write_capture("object", tmp_path / "ns", fmt="nerfstudio", size=32, views=6, supersample=1)
    rng = np.random.default_rng(0)
    sky = np.array([0.8, 0.82, 0.85], np.float32)
    for path in sorted((capture.root / "images").glob("*.png")):
        image = np.clip(np.array([0.2, 0.55, 0.35]) + rng.uniform(-0.1, 0.1, (32, 32, 3)), 0, 1).astype(np.float32)
        image[:10] = sky  # the top 10 rows: a third of the image, under half of its border
        write_image(path, image)
    dataset = load_dataset(capture.root)
    frame = make_frame(dataset.cameras.c2w, loose_region(dataset.cameras), None, "none")
    pool = build_ray_pool(dataset, dataset.split("train"), frame, 1, "loss", torch.device("cpu"))
    np.testing.assert_allclose(backdrop_colour(pool).numpy(), sky, atol=3 / 255)
    assert float((border_colour(pool) - torch.from_numpy(sky)).abs().max()) > 0.1  # the median is no sky


def test_backdrop_silhouettes(tmp_path) -> None:
    capture = write_capture("object", tmp_path / "sil", fmt="nerfstudio", size=32, views=8, supersample=1)
    dataset = load_dataset(capture.root)
    silhouette = backdrop_silhouettes(dataset)
    assert silhouette is not None
    truth = np.asarray(read_image(capture.root / "gt" / "labels" / "frame_00003.png"))
    labels = truth if truth.ndim == 2 else truth[..., 0]
    agree = np.mean(silhouette(3) == (labels > 0))
    assert agree > 0.97


def test_a_textured_floor_filling_the_border_is_no_backdrop(tmp_path) -> None:
    """A green-screen floor is a surface the views show: pixels of its colour are not empty space. Mottled by
    ±0.06 it is no backdrop; the same floor flat (or with ±0.01 of sensor noise) is one."""
    from nerftwin.io.images import write_image

    capture = write_capture("object", tmp_path / "ns", fmt="nerfstudio", size=32, views=8, supersample=1)
    paths = sorted((capture.root / "images").glob("*.png"))
    rng = np.random.default_rng(0)
    green = np.array([0.2, 0.6, 0.3], np.float32)
    for amplitude, expected in ((0.06, False), (0.01, True), (0.0, True)):
        for path in paths:
            image = np.clip(green + rng.uniform(-amplitude, amplitude, (32, 32, 3)), 0, 1).astype(np.float32)
            image[12:20, 12:20] = [0.9, 0.1, 0.1]  # a red part in the middle
            write_image(path, image)
        assert (backdrop_silhouettes(load_dataset(capture.root)) is not None) == expected, amplitude


def test_grid_resolution_by_hand() -> None:
    c2w = np.eye(4)[None].repeat(3, axis=0)
    c2w[:, 2, 3] = [2.0, 2.0, 2.0]  # all 2 m from the box centre
    cams = Cameras(c2w, 80.0, 80.0, 32.0, 32.0, 64, 64)
    box = np.array([[-0.5, -0.5, -0.25], [0.5, 0.5, 0.25]])
    resolution, why = grid_resolution(box, cams, 1, 2**40)
    assert resolution == int(np.ceil(POINTS_PER_FOOTPRINT * 1.0 / (2.0 / 80.0)))  # 80
    assert "footprint" in why
    small, why = grid_resolution(box, cams, 1, 4 * 10**6, n_sh=4)  # 4 MB: about 10⁴ grid points
    cap = int((4 * 10**6 / 400 / 0.5) ** (1 / 3))  # 400 B a point; the box is half a cube
    assert small == max(RESOLUTION_MIN, cap) and "memory" in why
    coarse, why = grid_resolution(box, cams, 8, 2**40)  # images 8× smaller: 8× larger footprint → the minimum
    assert coarse == RESOLUTION_MIN and "minimum" in why
    wide, _ = ndc_resolution(100, np.array([1.0, 0.75, 0.25]), 2**40)
    assert wide == int(POINTS_PER_FOOTPRINT * 100)


def test_training_records_how_the_box_was_found(blender_object, tmp_path) -> None:
    from nerftwin.train.trainer import TrainConfig, train

    dataset = load_dataset(blender_object.root)
    train(dataset, tmp_path / "run", TrainConfig(model="fast", max_steps=2, batch_size=256, checkpoint_every=10))
    config = json.loads((tmp_path / "run" / "config.json").read_text())
    choice = config["frame"]["choice"]
    assert choice["method"] == "coarse_pass" and choice["layout"] == "inward"
    assert choice["resolution"] == config["model_config"]["resolution"]
    assert choice["voxel_size"] > 0 and choice["resolution_reason"]
    box = np.array(config["scene_box"])
    np.testing.assert_allclose(box, choice["box"], atol=1e-6)
    assert _holds(box, blender_object.extent, 0.05)


def test_sparse_points_bound_a_capture_that_has_them(tmp_path) -> None:
    from nerftwin.io.ply import PointCloud, write_ply

    capture = write_capture("object", tmp_path / "sfm", fmt="nerfstudio", size=24, views=8, supersample=1)
    rng = np.random.default_rng(1)
    xyz = rng.uniform(capture.extent[0], capture.extent[1], (500, 3)).astype(np.float32)
    write_ply(capture.root / "sparse_pc.ply", PointCloud(xyz, np.zeros((500, 3), np.uint8)))
    meta = json.loads((capture.root / "transforms.json").read_text())
    meta["ply_file_path"] = "sparse_pc.ply"
    (capture.root / "transforms.json").write_text(json.dumps(meta))
    choice = find_bounds(load_dataset(capture.root))
    assert choice.method == "sparse_points"
    lo, hi = np.percentile(xyz, 1, axis=0), np.percentile(xyz, 99, axis=0)
    pad = 0.1 * (hi - lo).max()
    np.testing.assert_allclose(choice.box, np.stack([lo - pad, hi + pad]), rtol=1e-5, atol=1e-6)


def test_a_box_under_three_quarters_of_the_region_is_searched_again(blender_object) -> None:
    """The second pass searches the first box grown by 3 % of its longest side; the box is where both agree, grown
    the same way."""
    dataset = load_dataset(blender_object.root)
    searched = []

    def inside(region: np.ndarray, lo: float, hi: float) -> np.ndarray:
        return region[0] + np.array([[lo], [hi]]) * (region[1] - region[0])

    def coarse(region: np.ndarray) -> np.ndarray:
        searched.append(region)
        return inside(searched[0], 0.2, 0.7) if len(searched) == 1 else inside(searched[0], 0.3, 0.8)

    choice = find_bounds(dataset, coarse=coarse)
    assert len(searched) == 2 and choice.passes == 2
    assert "a 100-step coarse pass over the loose region, then 30 steps over its box" in choice.describe()
    region, first = searched[0], inside(searched[0], 0.2, 0.7)
    pad = 0.03 * (first[1] - first[0]).max()
    np.testing.assert_allclose(searched[1], first + np.array([[-pad], [pad]]), atol=1e-9)
    both = inside(region, 0.3, 0.7)
    pad = 0.03 * (both[1] - both[0]).max()
    np.testing.assert_allclose(choice.box, both + np.array([[-pad], [pad]]), atol=1e-9)
    assert choice.to_dict()["passes"] == 2


def test_a_box_filling_the_region_is_searched_once(blender_object) -> None:
    dataset = load_dataset(blender_object.root)
    searched = []

    def coarse(region: np.ndarray) -> np.ndarray:
        searched.append(region)
        return region.copy()

    choice = find_bounds(dataset, coarse=coarse)
    assert len(searched) == 1 and choice.passes == 1 and "a 100-step coarse pass" in choice.describe()


def test_forward_blender_views_are_searched_where_they_meet_not_in_the_formats_cube(tmp_path) -> None:
    """A forward-facing tabletop in Blender format, 2.7 m across and centred 1.3 m off the origin: Blender's
    ±1.5 m cube leaves 44 % of it out along x; the region where the cameras' axes meet holds it."""
    from nerftwin.synthetic.formats import random_capture, write_spec_capture
    from nerftwin.train.bounds import _loose_region

    spec = random_capture(538)
    assert (spec.scene, spec.layout) == ("tabletop", "forward")
    capture = write_spec_capture(tmp_path / "forward", spec, "blender", size=24, views=8, supersample=1)
    dataset = load_dataset(capture.root)
    extent = capture.extent
    cube = np.asarray(dataset.scene_box)
    assert dataset.scene_box_is_loose and not _holds(cube, extent, 0.0)  # the case: the convention cuts it
    region = _loose_region(dataset, "forward")
    assert _holds(region, extent, 0.0)
    assert np.all(region[1] - region[0] < 3.5 * (extent[1] - extent[0]).max())  # about the scene, not 3 m around it


def test_a_textured_floor_to_the_border_is_no_flat_backdrop_for_the_coarse_pass(tmp_path) -> None:
    """The coarse pass learns a background only where the borders show a flat one: the sky above an orbit's
    tabletop is flat; a forward view whose green floor fills the border is not (its floor went empty)."""
    from nerftwin.render.frame import make_frame
    from nerftwin.synthetic.formats import write_random_capture
    from nerftwin.train.bounds import backdrop_is_flat
    from nerftwin.train.rays import build_ray_pool
    from nerftwin.train.step import backdrop_colour

    found = {}
    for seed, fmt in ((546, "instant_ngp"), (547, "nerfstudio")):  # a forward tabletop, an orbit tabletop
        capture = write_random_capture(tmp_path / str(seed), seed, fmt, size=48, views=8, supersample=1)
        dataset = load_dataset(capture.root)
        frame = make_frame(dataset.cameras.c2w, capture.scene_box, None, "none")
        pool = build_ray_pool(dataset, dataset.split("train"), frame, 1, "loss", torch.device("cpu"))
        assert pool.opaque
        found[(capture.spec.layout, fmt)] = backdrop_is_flat(pool, backdrop_colour(pool))
    assert found == {("forward", "instant_ngp"): False, ("orbit", "nerfstudio"): True}


@pytest.mark.slow(30)
def test_converging_forward_views_of_a_floor_to_the_borders_are_searched_and_bounded(tmp_path) -> None:
    """A forward tabletop in nerfstudio format: no depth bounds, no box, and a textured floor in every image
    border, so no backdrop to cut the scene out with. Its views converge, and the coarse pass finds the scene
    well inside the cube they meet in: bounded (it was left contracted, 26.0 dB against 35.7 with its box)."""
    from nerftwin.train.bounds import CoarseSearch

    capture = write_capture(
        "tabletop", tmp_path / "tab", fmt="nerfstudio", layout="forward", size=48, views=20, texture=True, supersample=1
    )
    dataset = load_dataset(capture.root)
    assert dataset.near_far is None and dataset.scene_box is None
    assert backdrop_silhouettes(dataset) is None  # the floor fills the borders: nothing to cut out
    choice = find_bounds(dataset, coarse=CoarseSearch(dataset, "loss", "white", torch.device("cpu")))
    assert (choice.method, choice.layout) == ("coarse_pass", "forward")
    objects = json.loads((capture.root / "gt" / "scene.json").read_text())["objects"]
    parts = [o for o in objects if o["name"] not in ("floor", "wall")]
    lo = np.min([o["bbox_min"] for o in parts], axis=0)
    hi = np.max([o["bbox_max"] for o in parts], axis=0)
    assert _holds(choice.box, np.stack([lo, hi]), 0.01 * (hi - lo).max())  # the parts on the floor are inside
    assert (choice.box[1] - choice.box[0]).max() < 0.75 * (choice.region[1] - choice.region[0]).max()


@pytest.mark.slow(20)
def test_fern_without_its_depth_bounds_fills_the_cube_its_views_meet_in_and_stays_unbounded(tmp_path) -> None:
    """Fern's photos and poses written as nerfstudio's transforms.json, which has no near/far: its views converge,
    but the scene reaches far back, so the coarse pass's box fills the cube and the capture stays contracted."""
    from conftest import shared_capture
    from nerftwin.io.transforms import write_transforms
    from nerftwin.train.bounds import CoarseSearch

    fern = load_dataset(shared_capture("fern"))
    (tmp_path / "images").mkdir()
    paths = []
    for path in fern.image_paths:
        (tmp_path / "images" / path.name).symlink_to(path)
        paths.append(f"images/{path.name}")
    write_transforms(tmp_path / "transforms.json", fern.cameras, paths)
    dataset = load_dataset(tmp_path)
    assert dataset.near_far is None and dataset.scene_box is None
    choice = find_bounds(dataset, coarse=CoarseSearch(dataset, "loss", "white", torch.device("cpu")))
    assert (choice.method, choice.box, choice.passes) == ("cameras", None, 1)
    assert "filling the cube" in choice.describe()
