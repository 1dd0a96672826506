"""Random layouts for the isolation benchmark: what is drawn is what the benchmark promises."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from nerftwin.errors import InputError
from nerftwin.synthetic.clouds import KIND_BACKDROP, export_like_cloud
from nerftwin.synthetic.layouts import BASE_DENSITY, GAP_RANGE, layout_cloud, random_layout, score_isolation
from nerftwin.synthetic.scene import ColourBand
from nerftwin.synthetic.scenes import BACKDROPS


def test_colour_band_along_a_direction_paints_a_slanted_slab():
    band = ColourBand(axis=2, lo=0.0, hi=0.1, colour=(0, 1, 0), direction=(np.sqrt(0.5), 0.0, np.sqrt(0.5)))
    points = np.array(
        [[0.05, 0, 0.05], [0.1, 0, 0.1], [0.0, 5.0, 0.0], [-0.01, 0, 0]]
    )  # x + z over √2: 0.0707, 0.141, 0, -0.007
    assert band.covers(points).tolist() == [True, False, True, False]
    assert ColourBand(axis=1, lo=1.0, hi=6.0, colour=(0, 1, 0)).covers(points).tolist() == [False, False, True, False]


@pytest.mark.parametrize("seed", range(3))
def test_parts_stand_apart_on_the_floor_with_stripes_narrower_than_themselves(seed):
    scene = random_layout(seed, "green")
    parts = [obj for obj in scene.objects if obj.category == "object"]
    assert 1 <= len(parts) <= 6 and [o.name for o in scene.objects[:2]] == ["floor", "wall"]
    rng = np.random.default_rng(0)
    surfaces = [scene.sample_surfaces(1e6, rng, objects=[k])["xyz"] for k in range(2, len(scene.objects))]
    for i, a in enumerate(surfaces):
        assert a[:, 2].min() == pytest.approx(0.0, abs=1e-3)  # standing on the floor (a sphere touches it at a point)
        gaps = [cKDTree(b).query(a)[0].min() for j, b in enumerate(surfaces) if j != i]
        if gaps:
            assert min(gaps) >= GAP_RANGE[0] - 0.002  # sampled at a point per mm²: a true gap of at least 2.5 cm
    for part, points in zip(parts, surfaces):
        assert len(part.bands) <= 3
        painted = np.all(np.isclose(part.albedo(points), BACKDROPS["green"]), axis=1)
        assert painted.mean() < 0.9  # never painted all over in the backdrop's colour
        for band in part.bands:
            assert 0.0 < band.hi - band.lo <= 0.03 + 1e-12


def test_layout_cloud_draws_its_noise_density_and_light_as_stated():
    layout = layout_cloud(3, "white", noise=0.002, density_factor=1.0)
    truth = layout.truth
    floor = truth.label == 1
    offsets = truth.cloud.xyz[floor].astype(np.float64) - truth.surface[floor]
    assert np.std(offsets) == pytest.approx(0.002, rel=0.05)
    area = float(np.prod(2 * np.asarray(truth.scene.objects[0].primitives[0].half[:2])))
    assert floor.sum() / area == pytest.approx(BASE_DENSITY, rel=0.1)  # the floor is hidden only under the parts
    assert layout.backdrop == "white" and layout.n_parts == sum(o.category == "object" for o in truth.scene.objects)
    assert set(np.unique(truth.kind[truth.label <= 2])) <= {0, KIND_BACKDROP}


def test_uneven_light_spans_the_ratio_across_the_scene():
    scene = random_layout(0, "grey", n_parts=1)
    flat = export_like_cloud(
        scene, 50_000.0, colour_noise=0.0, brightness_drift=0.0, contact_shadow=0.0, contact_bleed=0.0, seed=1
    )
    lit = export_like_cloud(
        scene,
        50_000.0,
        colour_noise=0.0,
        brightness_drift=0.0,
        contact_shadow=0.0,
        contact_bleed=0.0,
        light_ratio=2.0,
        light_axis=(1.0, 0.0, 0.0),
        seed=1,
    )
    floor = flat.label == 1
    ratio = lit.cloud.rgb[floor, 1].astype(float) / np.maximum(flat.cloud.rgb[floor, 1].astype(float), 1.0)
    x = flat.cloud.xyz[floor, 0]
    lo, hi = scene.scene_box[:, 0]
    assert np.median(ratio[x < lo + 0.05 * (hi - lo)]) == pytest.approx(2**-0.5, rel=0.05)
    assert np.median(ratio[x > hi - 0.05 * (hi - lo)]) == pytest.approx(2**0.5, rel=0.05)


def test_score_isolation_counts_splits_merges_and_extras():
    truth = layout_cloud(2, "green", n_parts=2, density_factor=0.5, noise=0.0).truth
    labels = truth.label
    perfect = np.where(labels == 3, 0, np.where(labels == 4, 1, -1))
    score = score_isolation(perfect, truth)
    assert score["count_ok"] and score["worst_precision"] == 1.0 and score["worst_recall"] == 1.0
    merged = np.where((labels == 3) | (labels == 4), 0, -1)
    score = score_isolation(merged, truth)
    assert not score["count_ok"] and score["worst_recall"] == 0.0  # one part matched by none
    half = perfect.copy()
    first = np.flatnonzero(labels == 3)
    half[first[: len(first) // 2]] = 2  # part_0 split in two
    score = score_isolation(half, truth)
    assert not score["count_ok"] and score["objects"]["part_0"]["n_objects"] == 2
    assert score["objects"]["part_0"]["recall"] == pytest.approx(1 - (len(first) // 2) / len(first), abs=1e-3)


def test_bad_layout_arguments_say_what_to_change():
    with pytest.raises(InputError, match="backdrop"):
        random_layout(0, "purple")
    with pytest.raises(InputError, match="n_parts"):
        random_layout(0, "green", n_parts=0)


def test_seen_from_drops_what_no_camera_of_the_orbit_sees():
    from nerftwin.synthetic.clouds import orbit_directions, seen_from
    from nerftwin.synthetic.primitives import Sphere
    from nerftwin.synthetic.scene import Scene, SceneObject

    directions = orbit_directions()
    assert directions.shape == (36, 3) and np.allclose(np.linalg.norm(directions, axis=1), 1.0)
    assert np.allclose(np.degrees(np.arcsin(directions[:, 2])).reshape(3, 12), [[20.0], [37.5], [55.0]])
    ball = SceneObject("ball", "object", (0.2, 0.2, 0.8), [Sphere((0.0, 0.0, 0.02), 0.02)])
    scene = Scene("test", [ball], background=(1.0, 1.0, 1.0), scene_box=np.array([[-0.1, -0.1, 0.0], [0.1, 0.1, 0.1]]))
    up, down = (0.0, 0.0, 1.0), (0.0, 0.0, -1.0)
    points = np.array(
        [
            [0.002, 0.0, 0.0],  # floor at 0.1 r from the contact: every ray from it runs into the ball
            [0.012, 0.0, 0.0],  # floor at 0.6 r: a low camera looking out sees under the overhang
            [0.1, 0.0, 0.0],  # floor far away
            [0.0, 0.0, 0.04],  # the ball's top
            [0.0, 0.0, 0.0],  # its underside, facing the floor
        ]
    )
    normals = np.array([up, up, up, up, down])
    # By hand, the 0.6 r floor point and a ray out at 20°: with oc = (0.012, 0, -0.02) and d = (cos 20°, 0, sin 20°),
    # b = oc·d = 0.0044 > 0 (the ball is behind) and b² - |oc|² + r² = -1.25e-4 < 0: no hit. At 0.1 r every
    # direction of the orbit hits the ball.
    assert seen_from(scene, points, normals, directions).tolist() == [False, True, True, True, False]
