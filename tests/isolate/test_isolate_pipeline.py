"""The isolate stage end to end on synthetic NeRF-like clouds: the issue's quality bar and errors."""

import numpy as np
import pytest

from nerftwin.errors import InputError
from nerftwin.isolate.cluster import NOISE
from nerftwin.isolate.pipeline import IsolateConfig, isolate_objects
from nerftwin.synthetic.clouds import SyntheticCloud, tabletop_cloud


def _scores(truth: SyntheticCloud, objects: np.ndarray) -> dict[str, tuple[float, float]]:
    """Per found object: (precision, recall) against the ground-truth object it mostly holds.

    Asserts the matching is one to one (no object found twice, none merged into another).
    """
    found = {}
    for k in range(int(objects.max()) + 1):
        sel = objects == k
        labels, counts = np.unique(truth.label[sel], return_counts=True)
        major = int(labels[np.argmax(counts)])
        name = truth.name(major)
        assert name not in found, f"{name} was found twice"
        gt = truth.label == major
        tp = int((sel & gt).sum())
        found[name] = (tp / int(sel.sum()), tp / int(gt.sum()))
    return found


def _assert_quality_bar(truth: SyntheticCloud, objects: np.ndarray) -> None:
    scores = _scores(truth, objects)
    expected = {truth.name(k) for k in truth.object_labels}
    assert set(scores) == expected, f"found {sorted(scores)}, expected {sorted(expected)}"  # all found, no extras
    for name, (precision, recall) in scores.items():
        assert precision >= 0.98 and recall >= 0.98, (name, precision, recall)


@pytest.fixture(scope="module")
def tabletop():
    return tabletop_cloud(n_points=100_000, seed=0)


@pytest.fixture(scope="module")
def default_result(tabletop):
    return isolate_objects(tabletop.cloud.xyz, tabletop.cloud.rgb)


def test_quality_bar_with_auto_hsv(tabletop, default_result):
    assert default_result.thresholds.auto
    _assert_quality_bar(tabletop, default_result.objects)


def test_the_green_stripe_is_recovered(tabletop, default_result):
    cylinder = tabletop.label == next(k for k in tabletop.object_labels if tabletop.name(k) == "blue_cylinder")
    stripe = cylinder & default_result.background
    assert stripe.sum() > 50  # the colour filter did remove it …
    assert (default_result.objects[stripe] != NOISE).mean() >= 0.98  # … and recovery brought it back
    assert default_result.recovered[stripe].mean() >= 0.98


@pytest.mark.parametrize("seed, n_points", [(1, 60_000), pytest.param(3, 300_000, marks=pytest.mark.slow)])
def test_quality_bar_other_clouds(seed, n_points):
    # seed 3 at 300 k points puts a floater between the sphere and the bracket: without the
    # outlier test DBSCAN merges them
    truth = tabletop_cloud(n_points=n_points, seed=seed)
    _assert_quality_bar(truth, isolate_objects(truth.cloud.xyz, truth.cloud.rgb).objects)


def test_quality_bar_on_a_pale_green_screen_like_the_papers():
    truth = tabletop_cloud(n_points=60_000, seed=2, backdrop_colour=(0.55, 0.75, 0.60))
    _assert_quality_bar(truth, isolate_objects(truth.cloud.xyz, truth.cloud.rgb).objects)


def test_the_papers_radius_rule_swallows_the_floor(tabletop, default_result):
    paper = isolate_objects(tabletop.cloud.xyz, tabletop.cloud.rgb, IsolateConfig(recover="radius"))
    scores = _scores(tabletop, paper.objects)
    assert min(p for p, _ in scores.values()) < 0.95  # a ring of floor joins every object
    assert min(r for _, r in scores.values()) >= 0.98
    floor = tabletop.label == 1
    assert (paper.objects[floor] != NOISE).sum() > 10 * (default_result.objects[floor] != NOISE).sum()


def test_without_recovery_the_stripe_is_lost(tabletop):
    bare = isolate_objects(tabletop.cloud.xyz, tabletop.cloud.rgb, IsolateConfig(recover="none"))
    scores = _scores(tabletop, bare.objects)
    assert scores["blue_cylinder"][1] < 0.95 and not bare.recovered.any()


def test_largest_and_n_objects(tabletop, default_result):
    sizes = [int((default_result.objects == k).sum()) for k in range(default_result.n_objects)]
    assert sizes == sorted(sizes, reverse=True)
    largest = isolate_objects(tabletop.cloud.xyz, tabletop.cloud.rgb, IsolateConfig(objects="largest"))
    assert largest.n_objects == 1
    two = isolate_objects(tabletop.cloud.xyz, tabletop.cloud.rgb, IsolateConfig(objects="2"))
    assert two.n_objects == 2


def test_given_paper_thresholds_are_used_as_written(tabletop):
    config = IsolateConfig(hsv_lower=(66, 24, 141), hsv_upper=(101, 67, 206), recover="none")
    part = tabletop.cloud.subset(slice(0, 20_000))
    result = isolate_objects(part.xyz, part.rgb, config)
    assert result.thresholds.to_json() == {"h": [66, 101], "s": [24, 67], "v": [141, 206], "auto": False}
    # this screen's green is far more saturated (S ≈ 160): the paper's ranges keep it all
    assert result.background.mean() < 0.01


def _two_plates() -> tuple[np.ndarray, np.ndarray]:
    g = np.arange(0.0, 0.1, 0.002)
    plate = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    xyz = np.concatenate(
        [
            np.column_stack([plate, np.zeros(len(plate))]),
            np.column_stack([plate, np.full(len(plate), 0.03)]),
            [[0.05, 0.05, 0.015]],
        ]
    )
    rgb = np.tile(np.array([[200, 30, 30]], dtype=np.uint8), (len(xyz), 1))
    return xyz, rgb


def test_a_lone_floater_does_not_merge_two_objects():
    xyz, rgb = _two_plates()
    config = IsolateConfig(hsv_lower=(60, 200, 200), hsv_upper=(61, 201, 201), recover="none")
    assert isolate_objects(xyz, rgb, config).n_objects == 2
    config.outlier_factor = 0.0  # the plain DBSCAN of the paper
    assert isolate_objects(xyz, rgb, config).n_objects == 1


def test_errors(tabletop):
    xyz, rgb = tabletop.cloud.xyz[:2000], tabletop.cloud.rgb[:2000]
    with pytest.raises(InputError, match="empty"):
        isolate_objects(np.zeros((0, 3)), np.zeros((0, 3), np.uint8))
    with pytest.raises(InputError, match="no colours"):
        isolate_objects(xyz, None)
    with pytest.raises(InputError, match="remove all"):
        isolate_objects(xyz, rgb, IsolateConfig(hsv_lower=(0, 0, 0), hsv_upper=(179, 255, 255)))
    with pytest.raises(InputError, match="eps must be positive"):
        isolate_objects(xyz, rgb, IsolateConfig(eps=0.0))
    with pytest.raises(InputError, match="eps must be positive"):
        isolate_objects(xyz, rgb, IsolateConfig(eps=-0.02))
    with pytest.raises(InputError, match="found no cluster"):
        isolate_objects(xyz, rgb, IsolateConfig(min_points=100_000))
    with pytest.raises(InputError, match="both"):
        isolate_objects(xyz, rgb, IsolateConfig(hsv_lower=(66, 24, 141)))
    with pytest.raises(InputError, match="outside"):
        isolate_objects(xyz, rgb, IsolateConfig(hsv_lower=(66, 24, 141), hsv_upper=(190, 67, 206)))
    with pytest.raises(InputError, match="--recover must be"):
        isolate_objects(xyz, rgb, IsolateConfig(recover="kdtree"))
    with pytest.raises(InputError, match="NaN"):
        isolate_objects(np.full((3, 3), np.nan), np.zeros((3, 3), np.uint8))


def _with_floor_bridge_and_leak(truth: SyntheticCloud) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The tabletop cloud plus a dark 'shadow' strip on the floor joining the red box to the yellow
    sphere, and a grey patch 4 cm under the floor (a NeRF depth running on through a thin floor)."""
    rng = np.random.default_rng(5)
    xyz, rgb = truth.cloud.xyz.astype(np.float64), truth.cloud.rgb
    a, b = np.array([-0.12, -0.05]), np.array([0.02, -0.15])  # the two parts' centres on the floor (scenes.py)
    u = rng.random(4000)
    strip = np.column_stack(
        [a[0] + u * (b[0] - a[0]), a[1] + u * (b[1] - a[1]) + rng.normal(0, 0.01, 4000), rng.normal(0, 0.001, 4000)]
    )
    leak = np.column_stack(
        [rng.uniform(-0.3, 0.3, 3000), rng.uniform(-0.3, 0.3, 3000), -0.04 + rng.normal(0, 0.002, 3000)]
    )
    extra = np.concatenate([strip, leak])
    colours = np.concatenate([np.full((4000, 3), 40), np.full((3000, 3), 150)]).astype(np.uint8)
    added = np.zeros(len(xyz) + len(extra), dtype=bool)
    added[len(xyz) :] = True
    return np.concatenate([xyz, extra]), np.concatenate([rgb, colours]), added


def test_drop_on_planes_keeps_shadows_and_leaks_out_of_the_objects(tabletop):
    xyz, rgb, added = _with_floor_bridge_and_leak(tabletop)
    plain = isolate_objects(xyz, rgb, IsolateConfig())
    assert (
        plain.n_objects != 4 or (plain.objects[added] != NOISE).any()
    )  # the strip bridges two parts or the leak is an object
    dropped = isolate_objects(xyz, rgb, IsolateConfig(drop_on_planes=True))
    assert (dropped.objects[added] == NOISE).all()
    left_out = dropped.on_plane | dropped.shaded  # the dark strip is the floor in shadow, or else on the floor's plane
    assert left_out[added].mean() > 0.99
    assert dropped.counts()["on_plane"] + dropped.counts()["shaded"] >= added.sum()
    n = len(tabletop.cloud.xyz)
    scores = _scores(tabletop, dropped.objects[:n])
    assert set(scores) == {tabletop.name(k) for k in tabletop.object_labels}
    for name, (precision, recall) in scores.items():
        assert precision >= 0.98 and recall >= 0.85, (
            name,
            precision,
            recall,
        )  # the band along the floor costs some recall


def _two_dense_balls_with_a_skin(seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Two 3 cm balls 1.2 cm apart, sampled densely (a NeRF export), each wrapped in a 1 cm skin of fuzz
    at a tenth of the density: at the paper's ε = 2 cm the skins link the balls. Returns xyz, rgb, ball."""
    rng = np.random.default_rng(seed)
    parts, ball = [], []
    for k, centre in enumerate(([0.0, 0.0, 0.0], [0.072, 0.0, 0.0])):
        direction = rng.normal(size=(40_000, 3))
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
        surface = centre + 0.03 * direction[:36_000]
        skin = centre + (0.03 + rng.uniform(0.0, 0.01, (4_000, 1))) * direction[36_000:]
        parts += [surface, skin]
        ball += [np.full(36_000, k), np.full(4_000, k)]
    xyz = np.concatenate(parts)
    return xyz, np.tile(np.array([[200, 30, 30]], dtype=np.uint8), (len(xyz), 1)), np.concatenate(ball)


def test_eps_from_density_splits_what_the_papers_eps_merges():
    from nerftwin.isolate.cluster import neighbour_distance

    xyz, rgb, ball = _two_dense_balls_with_a_skin()
    base = dict(hsv_lower=(60, 200, 200), hsv_upper=(61, 201, 201), recover="none", outlier_factor=0.0)
    assert (
        isolate_objects(xyz, rgb, IsolateConfig(**base)).n_objects == 1
    )  # ε = 2 cm bridges the 1.2 cm gap through the skins
    dense = isolate_objects(xyz, rgb, IsolateConfig(**base, eps_density=2.5))
    reference = np.median(
        np.sort(np.linalg.norm(xyz[:2000, None] - xyz[None, :2000], axis=2), axis=1)[:, 9]
    )  # brute force: 10 points, itself first
    sample = neighbour_distance(xyz[:2000], 10, max_samples=10_000)  # all 2000: exact
    assert sample == pytest.approx(reference, rel=1e-9)
    assert dense.eps == pytest.approx(2.5 * neighbour_distance(xyz, 10), rel=1e-9) and dense.eps < 0.01
    assert dense.n_objects == 2
    surface = np.tile(np.arange(40_000) < 36_000, 2)
    majority = [np.bincount(dense.objects[(ball == k) & surface & (dense.objects >= 0)]).argmax() for k in (0, 1)]
    assert majority[0] != majority[1]
    for k in (0, 1):
        assert (
            dense.objects[(ball == k) & surface] == majority[k]
        ).mean() > 0.99  # the skins are noise (no recovery here)
    with pytest.raises(InputError, match="eps-density"):
        IsolateConfig(eps_density=-1.0).validate()


def test_floaters_beside_a_part_are_not_recovered_into_it():
    """Lone floaters 8–18 mm off a part are local outliers: kept out of DBSCAN, and no longer put back by recovery
    (within τ = 2 cm); the part's own points all stay."""
    rng = np.random.default_rng(3)
    floor = np.c_[rng.uniform(-0.1, 0.1, 8000), rng.uniform(-0.1, 0.1, 8000), rng.normal(0.0, 0.0005, 8000)]
    floor = floor[np.abs(floor[:, :2]).max(axis=1) > 0.021]  # the box stands on it
    side = rng.integers(0, 4, 1500)
    along, up = rng.uniform(-0.02, 0.02, 1500), rng.uniform(0.0, 0.04, 1500)
    walls = np.where(side[:, None] < 2, np.c_[np.where(side == 0, -0.02, 0.02), along, up], 0.0)
    walls[side >= 2] = np.c_[along, np.where(side == 2, -0.02, 0.02), up][side >= 2]
    lid = np.c_[rng.uniform(-0.02, 0.02, 400), rng.uniform(-0.02, 0.02, 400), np.full(400, 0.04)]
    part = np.concatenate([walls, lid])
    angle = np.arange(8) * np.pi / 4 + 0.2  # lone floaters, 3 cm and more apart
    reach = 0.02 + rng.uniform(0.008, 0.018, 8)
    air = np.c_[reach * np.cos(angle) / np.abs(np.cos(angle)).clip(0.7), reach * np.sin(angle), np.full(8, 0.02)]
    xyz = np.concatenate([floor, part, air])
    rgb = np.concatenate(
        [
            np.tile([[40, 180, 60]], (len(floor), 1)),
            np.tile([[200, 40, 40]], (len(part), 1)),
            rng.integers(60, 255, size=(len(air), 3)) * np.array([1, 0, 1]),  # magenta to red: no backdrop
        ]
    )
    rgb = np.clip(rgb + rng.normal(0.0, 4.0, rgb.shape), 0, 255).astype(np.uint8)  # a field's colour noise
    result = isolate_objects(xyz, rgb)
    objects = result.objects
    n_floor, n_part = len(floor), len(part)
    assert result.n_objects == 1
    assert (objects[n_floor : n_floor + n_part] == 0).mean() > 0.995
    floaters = objects[n_floor + n_part :]
    assert result.outliers[n_floor + n_part :].all()  # the LOF test kept them out of DBSCAN
    assert (floaters == NOISE).all(), floaters
