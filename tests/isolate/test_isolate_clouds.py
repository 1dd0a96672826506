"""The synthetic NeRF-like tabletop cloud used by the isolate tests and benchmark (nerftwin.synthetic.clouds)."""

import numpy as np
import pytest

from nerftwin.errors import InputError
from nerftwin.isolate.colour import rgb_to_hsv
from nerftwin.synthetic.clouds import FLOATER, KIND_BACKDROP, KIND_FLOATER, KIND_OBJECT, tabletop_cloud
from nerftwin.synthetic.scenes import BACKDROP_GREEN


@pytest.fixture(scope="module")
def truth():
    return tabletop_cloud(n_points=30_000, seed=5)


def test_labels_kinds_and_sizes(truth):
    cloud = truth.cloud
    assert cloud.rgb.dtype == np.uint8 and cloud.rgb.shape == (len(cloud), 3)
    assert 30_000 * 0.95 < len(cloud) < 30_000 * 1.05
    names = {truth.name(k) for k in truth.object_labels}
    assert names == {"red_box", "blue_cylinder", "yellow_sphere", "grey_bracket"}
    for label in truth.object_labels:
        assert (truth.kind[truth.label == label] == KIND_OBJECT).all()
    assert (truth.kind[np.isin(truth.label, [1, 2])] == KIND_BACKDROP).all()
    floaters = truth.label == FLOATER
    assert (truth.kind[floaters] == KIND_FLOATER).all()
    # 1 % scattered + 8 clumps of 15–40 points per 100 000 (at least 5 each)
    assert 300 + 8 * 5 <= floaters.sum() <= 300 + 8 * 12
    assert truth.cloud.xyz[floaters, 2].min() > 0.0  # all in the air above the floor


def test_deterministic_and_seeded():
    a, b, c = (
        tabletop_cloud(n_points=5000, seed=1),
        tabletop_cloud(n_points=5000, seed=1),
        tabletop_cloud(n_points=5000, seed=2),
    )
    np.testing.assert_array_equal(a.cloud.xyz, b.cloud.xyz)
    np.testing.assert_array_equal(a.cloud.rgb, b.cloud.rgb)
    assert len(a.cloud) != len(c.cloud) or not np.array_equal(a.cloud.xyz, c.cloud.xyz)


def test_surface_points_lie_on_the_objects(truth):
    # the floor's points are at z = 0 within the 1.5 mm position noise
    floor = truth.label == 1
    z = truth.cloud.xyz[floor, 2]
    assert abs(z.mean()) < 2e-4 and 0.0012 < z.std() < 0.0018
    sphere = truth.label == next(k for k in truth.object_labels if truth.name(k) == "yellow_sphere")
    r = np.linalg.norm(truth.cloud.xyz[sphere] - np.array([0.02, -0.15, 0.04]), axis=1)
    assert abs(np.median(r) - 0.04) < 5e-4


def test_colours_are_shaded_and_noisy_but_keep_their_hue(truth):
    hsv = rgb_to_hsv(truth.cloud.rgb)
    floor = truth.label == 1
    # backdrop green: H ≈ 73 in OpenCV's scale (145.7° / 2), its brightness varies (shading, drift, shadows)
    assert abs(np.median(hsv[floor, 0]) - 73) <= 1
    assert hsv[floor, 2].std() > 10
    green = np.array(BACKDROP_GREEN)
    assert np.abs(truth.cloud.rgb[floor] / 255.0 - green).mean() > 0.02  # not the flat albedo
    # the blue cylinder carries a backdrop-green stripe at z ∈ [5, 7] cm
    cylinder = truth.label == next(k for k in truth.object_labels if truth.name(k) == "blue_cylinder")
    z = truth.cloud.xyz[:, 2]
    stripe = cylinder & (z > 0.053) & (z < 0.067)
    assert np.median(np.abs(hsv[stripe, 0].astype(int) - 73)) <= 2
    assert np.median(hsv[cylinder & (z > 0.08), 0]) > 100  # blue above it


def test_other_backdrop_colour():
    grey = tabletop_cloud(n_points=5000, seed=0, backdrop_colour=(0.8, 0.8, 0.8))
    assert np.median(rgb_to_hsv(grey.cloud.rgb)[grey.label == 1, 1]) < 20  # unsaturated
    assert grey.scene.objects[0].colour == (0.8, 0.8, 0.8)


def test_bad_arguments():
    with pytest.raises(InputError):
        tabletop_cloud(n_points=10)
    with pytest.raises(InputError):
        tabletop_cloud(floater_fraction=1.5)
