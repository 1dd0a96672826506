"""Parts cut by backdrop-coloured stripes come back whole; parts that merely stand close stay apart.

Each scene is a floor and a back wall in the backdrop's colour with parts on the floor, sampled as a
NeRF export would give it (``export_like_cloud``: shading, noise, floaters, uneven light, contact
shadows); counts, precision and recall are checked against the per-point truth labels.
"""

from __future__ import annotations

import numpy as np
import pytest

from nerftwin.isolate.cluster import NOISE
from nerftwin.isolate.pipeline import IsolateConfig, isolate_objects
from nerftwin.isolate.recover import CHAIN_STEPS, absorb_painted, rejoin_objects
from nerftwin.synthetic.clouds import export_like_cloud
from nerftwin.synthetic.layouts import score_isolation
from nerftwin.synthetic.primitives import Box, Cylinder
from nerftwin.synthetic.scene import ColourBand, Scene, SceneObject
from nerftwin.synthetic.scenes import BACKDROPS

GREEN = BACKDROPS["green"]


def _scene(
    parts: list[SceneObject], backdrop: tuple[float, float, float] = GREEN, floor_bands: list[ColourBand] | None = None
) -> Scene:
    floor = SceneObject(
        "floor",
        "backdrop",
        backdrop,
        [Box((0.0, 0.0, -0.01), (0.25, 0.25, 0.01), faces=("+z",))],
        bands=floor_bands or [],
    )
    wall = SceneObject("wall", "backdrop", backdrop, [Box((0.0, 0.26, 0.15), (0.25, 0.01, 0.15), faces=("-y",))])
    box = np.array([[-0.25, -0.25, -0.02], [0.25, 0.27, 0.3]])
    return Scene("test", [floor, wall] + parts, background=(0.8, 0.8, 0.8), scene_box=box, texture_cell=0.02)


def _cloud(scene: Scene, seed: int = 0, noise: float = 0.001):
    return export_like_cloud(
        scene,
        150_000.0,
        position_noise=noise,
        light_ratio=2.0,
        light_axis=(0.6, 0.8, 0.0),
        clump_box=((-0.2, -0.2, 0.12), (0.2, 0.2, 0.25)),
        seed=seed,
    )


def _cylinder(name: str, centre: tuple[float, float], bands: list[ColourBand], colour=(0.15, 0.25, 0.8)) -> SceneObject:
    return SceneObject(name, "object", colour, [Cylinder((centre[0], centre[1], 0.05), 0.03, 0.05)], bands=bands)


def _check(truth, config: IsolateConfig | None = None, bar: float = 0.98) -> dict:
    result = isolate_objects(truth.cloud.xyz, truth.cloud.rgb, config or IsolateConfig())
    score = score_isolation(result.objects, truth)
    assert score["count_ok"], score
    for name, item in score["objects"].items():
        assert item["precision"] >= bar and item["recall"] >= bar, (name, item)
    return score | {"result": result}


WHOLE_GREEN = {"hsv_lower": (55, 80, 10), "hsv_upper": (90, 255, 255)}
"""Every shade of the green as backdrop, the stripes' sides away from the light too: the stripes then really cut."""


def _cut_then_rejoined(truth, name: str) -> list:
    """Check that without the rejoin the stripes split part ``name``, with it the part is whole; returns the joins."""
    split = isolate_objects(truth.cloud.xyz, truth.cloud.rgb, IsolateConfig(rejoin=False, **WHOLE_GREEN))
    assert score_isolation(split.objects, truth)["objects"][name]["n_objects"] >= 2
    return _check(truth, IsolateConfig(**WHOLE_GREEN))["result"].rejoins


def test_one_stripe_wider_than_eps_cuts_a_cylinder_and_the_rejoin_makes_it_whole():
    stripe = ColourBand(axis=2, lo=0.04, hi=0.07, colour=GREEN)  # 3 cm: wider than ε, the halves are two clusters
    truth = _cloud(_scene([_cylinder("striped", (0.0, 0.0), [stripe])]))
    joins = _cut_then_rejoined(truth, "striped")  # recovery alone leaves the halves apart: what the issue saw
    _check(truth)  # and with the defaults (auto HSV)
    assert len(joins) == 1 and len(joins[0].clusters) == 2 and joins[0].object == 0
    side = 2 * np.pi * 0.03 * 0.1
    assert joins[0].n_linking > 0.5 * int((truth.label == 3).sum()) * (2 * np.pi * 0.03 * 0.03) / (
        side + np.pi * 0.03**2
    )  # most of the stripe


def test_two_stripes_cut_a_part_in_three_and_it_comes_back_whole():
    bands = [
        ColourBand(axis=2, lo=0.01, hi=0.04, colour=GREEN),
        ColourBand(axis=2, lo=0.055, hi=0.085, colour=GREEN),
    ]  # 3 cm each
    truth = _cloud(_scene([_cylinder("two_stripes", (0.0, 0.0), bands)]), seed=1)
    joins = _cut_then_rejoined(truth, "two_stripes")
    assert sum(len(j.clusters) for j in joins) == 3 and {j.object for j in joins} == {0}  # three pieces, one object
    _check(truth)


def test_a_stripe_at_45_degrees_does_not_split_a_box():
    direction = tuple(np.array([1.0, 0.0, 1.0]) / np.sqrt(2.0))
    box = SceneObject(
        "slanted",
        "object",
        (0.8, 0.2, 0.1),
        [Box((0.0, 0.0, 0.04), (0.05, 0.03, 0.04))],
        bands=[ColourBand(axis=2, lo=0.015, hi=0.04, colour=GREEN, direction=direction)],
    )
    truth = _cloud(_scene([box]), seed=2)
    painted = np.all(np.isclose(truth.scene.objects[2].albedo(truth.surface[truth.label == 3]), GREEN), axis=1)
    assert 0.1 < painted.mean() < 0.5  # the stripe is really there, across the part
    assert len(_cut_then_rejoined(truth, "slanted")) == 1
    _check(truth)


def test_a_bar_painted_further_than_the_chain_reaches_comes_back_whole(monkeypatch):
    # A bar lying on the floor, its last 10 cm backdrop green: more than the chain's (1 + CHAIN_STEPS) τ.
    assert (1 + CHAIN_STEPS) * 0.02 < 0.10
    bar = SceneObject(
        "bar",
        "object",
        (0.8, 0.3, 0.1),
        [Box((0.0, 0.0, 0.008), (0.1, 0.008, 0.008))],
        bands=[ColourBand(axis=0, lo=0.0, hi=0.2, colour=GREEN)],
    )
    truth = _cloud(_scene([bar]), seed=3, noise=0.0005)
    painted = np.all(np.isclose(truth.scene.objects[2].albedo(truth.surface[truth.label == 3]), GREEN), axis=1)
    assert 0.4 < painted.mean() < 0.6
    # Scored above the floor's band (4 σ): the painted sides' last 2 mm lie among the floor's points.
    clear = truth.cloud.xyz[:, 2] > 0.002
    result = isolate_objects(truth.cloud.xyz, truth.cloud.rgb, IsolateConfig(**WHOLE_GREEN))
    score = score_isolation(result.objects, truth, keep=clear)
    assert score["count_ok"] and score["worst_precision"] >= 0.98 and score["worst_recall"] >= 0.98, score
    import nerftwin.isolate.pipeline as pipeline

    monkeypatch.setattr(pipeline, "absorb_painted", lambda xyz, objects, *args: objects)
    result = isolate_objects(truth.cloud.xyz, truth.cloud.rgb, IsolateConfig(**WHOLE_GREEN))
    assert score_isolation(result.objects, truth, keep=clear)["worst_recall"] < 0.95  # the chain alone stops short


def test_absorb_painted_by_hand():
    # Object 0: a 10 × 10 patch at z = 0 (5 mm spacing); object 1: one at x ≥ 0.2. Painted (backdrop-coloured)
    # sheets: A touches object 0 only; B touches both; C touches object 0 but has more points than it.
    grid = np.stack(np.meshgrid(np.arange(10), np.arange(10)), -1).reshape(-1, 2) * 0.005

    def flat(x0, n=10):
        xy = np.stack(np.meshgrid(np.arange(n), np.arange(10)), -1).reshape(-1, 2) * 0.005 + [x0, 0]
        return np.c_[xy, np.zeros(n * 10)]

    obj0, obj1 = np.c_[grid, np.zeros(100)], np.c_[grid + [0.2, 0], np.zeros(100)]
    a = flat(0.05, 4) + [0, 0, 0.0]  # x 0.05..0.065, next to object 0
    b = flat(0.1, 20) + [0, 0, 0.0]  # x 0.10..0.195: from object 0's reach to object 1's
    xyz = np.concatenate([obj0, obj1, a, b])
    objects = np.r_[np.zeros(100), np.ones(100), np.full(40, NOISE), np.full(200, NOISE)].astype(np.int64)
    objects[200] = 0  # one point of A already recovered by object 0
    objects[240], objects[439] = 0, 1  # B holds recovered points of both objects
    painted = np.r_[np.zeros(200, bool), np.ones(240, bool)]
    out = absorb_painted(xyz, objects, painted, eps=0.008, min_points=4)
    assert (out[200:240] == 0).all()  # A is object 0's
    assert (out[241:439] == NOISE).all()  # B is left alone
    c_xyz = np.concatenate([obj0, flat(0.05, 12)])  # C: 120 points beside object 0's 100
    c_obj = np.r_[np.zeros(100), np.full(120, NOISE)].astype(np.int64)
    c_obj[100] = 0
    out = absorb_painted(c_xyz, c_obj, np.r_[np.zeros(100, bool), np.ones(120, bool)], eps=0.008, min_points=4)
    assert (out[101:] == NOISE).all()  # outweighs the part: left alone


def test_two_parts_3cm_apart_with_a_green_band_between_them_on_the_floor_stay_two():
    # The floor's green runs between them, and both carry a green stripe at the same height facing
    # each other: recovery and rejoin must cross neither the floor nor the 3 cm of air.
    stripe = ColourBand(axis=2, lo=0.04, hi=0.07, colour=GREEN)
    left = _cylinder("left", (-0.045, 0.0), [stripe], colour=(0.8, 0.2, 0.1))  # radius 3 cm: a 3 cm gap between them
    right = _cylinder("right", (0.045, 0.0), [stripe])
    floor_band = [ColourBand(axis=0, lo=-0.015, hi=0.015, colour=GREEN)]
    truth = _cloud(_scene([left, right], floor_bands=floor_band), seed=3)
    no_planes = isolate_objects(truth.cloud.xyz, truth.cloud.rgb, IsolateConfig(max_planes=0))
    assert (
        score_isolation(no_planes.objects, truth)["n_found"] == 1
    )  # a rejoin over the floor's green joins them: the trap is real
    score = _check(truth)
    assert score["n_found"] == 2 and all(len(j.clusters) == 2 for j in score["result"].rejoins)


@pytest.mark.parametrize("name", ["white", "grey", "black"])
def test_hueless_backdrops_are_recognised_and_a_striped_part_isolated(name):
    colour = BACKDROPS[name]
    parts = [
        _cylinder(
            "striped", (-0.06, 0.0), [ColourBand(axis=2, lo=0.04, hi=0.065, colour=colour)], colour=(0.2, 0.4, 0.85)
        ),
        SceneObject("box", "object", (0.85, 0.55, 0.1), [Box((0.07, 0.0, 0.03), (0.03, 0.03, 0.03), yaw=0.4)]),
    ]
    truth = _cloud(_scene(parts, backdrop=colour), seed=4)
    score = _check(truth)
    assert score["result"].backdrop_kind == name
    assert score["result"].thresholds.h == (0, 179)  # hue says nothing on these backdrops


def test_rejoin_by_hand_links_only_through_dense_linking_points():
    # Two 2×2 cm patches of a plane 3 cm apart (wider than ε = 2 cm), 2 mm grid: 121 points each.
    grid = np.stack(np.meshgrid(np.arange(11) * 0.002, np.arange(11) * 0.002), -1).reshape(-1, 2)
    flat = lambda x0: np.column_stack([grid[:, 0] + x0, grid[:, 1], np.zeros(len(grid))])  # noqa: E731
    a, b = flat(0.0), flat(0.05)
    bridge = np.column_stack(
        [np.linspace(0.022, 0.048, 14).repeat(11), np.tile(grid[:11, 0], 14), np.zeros(154)]
    )  # a dense strip between
    xyz = np.concatenate([a, b, bridge])
    objects = np.concatenate([np.zeros(121), np.ones(121), np.zeros(77), np.ones(77)]).astype(
        np.int64
    )  # the strip half to each
    linking = np.arange(len(xyz)) >= 242
    clustered = ~linking
    out, joins = rejoin_objects(xyz, objects, linking, clustered, 0.02, 10)
    assert (out == 0).all() and len(joins) == 1 and joins[0].clusters == (0, 1) and joins[0].n_linking == 154
    # Without the strip's points as links the two patches stay apart.
    out, joins = rejoin_objects(xyz, objects, np.zeros(len(xyz), dtype=bool), clustered, 0.02, 10)
    assert joins == [] and (out == objects).all()
    # A single lone floater between them links nothing, though DBSCAN would make it a core point.
    lone = np.concatenate([a, b, [[0.035, 0.01, 0.0]]])
    objects = np.concatenate([np.zeros(121), np.ones(121), [0]]).astype(np.int64)
    out, joins = rejoin_objects(lone, objects, np.arange(243) == 242, np.arange(243) < 242, 0.02, 10)
    assert joins == [] and (out[:242] == objects[:242]).all()
    assert NOISE not in out[:242]
    # Patch b's stripe (its near 2 cm, linking points) 2.6 cm from patch a, and one floater that the first
    # DBSCAN gave a, 1.6 cm out from it and 1 cm from the stripe: one point touches the stripe, not an edge.
    stripe = flat(0.046)[grid[:, 0] <= 0.0041]  # x 4.6–5.0 cm: 33 points
    floater = [[0.036, 0.01, 0.0]]
    xyz = np.concatenate([a, b, stripe, floater])
    objects = np.concatenate([np.zeros(121), np.ones(121 + len(stripe)), [0]]).astype(np.int64)
    linking = np.r_[np.zeros(242, bool), np.ones(len(stripe), bool), False]
    clustered = ~linking
    out, joins = rejoin_objects(xyz, objects, linking, clustered, 0.02, 10, outlier_factor=0.0)
    assert joins == [] and (out == objects).all()
    # The same with ten points of a touching the stripe: an edge, joined.
    many = np.column_stack([np.full(10, 0.036), np.linspace(0.0, 0.02, 10), np.zeros(10)])
    xyz = np.concatenate([a, many, b, stripe])
    objects = np.concatenate([np.zeros(131), np.ones(121 + len(stripe))]).astype(np.int64)
    linking = np.r_[np.zeros(252, bool), np.ones(len(stripe), bool)]
    out, joins = rejoin_objects(xyz, objects, linking, ~linking, 0.02, 10, outlier_factor=0.0)
    assert len(joins) == 1 and (out == 0).all()


def test_the_object_preset_isolates_a_product_from_a_white_turntable_and_its_shadow():
    from nerftwin.pipeline.config import PRESETS

    white = BACKDROPS["white"]
    turntable = SceneObject("turntable", "backdrop", white, [Cylinder((0.0, 0.0, 0.01), 0.12, 0.01)])
    product = SceneObject(
        "product",
        "object",
        (0.75, 0.3, 0.1),
        [Box((0.0, 0.0, 0.05), (0.03, 0.02, 0.03), yaw=0.3)],
        bands=[ColourBand(axis=2, lo=0.035, hi=0.06, colour=white)],
    )  # a white label around it
    scene = _scene([product], backdrop=white)
    scene.objects.insert(2, turntable)
    truth = export_like_cloud(
        scene, 150_000.0, position_noise=0.001, contact_shadow=0.5, shadow_length=0.02, light_ratio=2.0, seed=6
    )
    preset = PRESETS["object"]
    config = IsolateConfig(
        objects=preset["objects"], drop_on_planes=preset["drop_on_planes"], eps_density=preset["eps_density"]
    )
    result = isolate_objects(truth.cloud.xyz, truth.cloud.rgb, config)
    assert result.backdrop_kind == "white" and result.n_objects == 1
    score = score_isolation(result.objects, truth)["objects"]["product"]
    assert score["precision"] >= 0.98 and score["recall"] >= 0.98, score
    on_turntable = (truth.label == 3) & (truth.cloud.xyz[:, 2] > 0.015)  # its top, where the shadow falls
    assert (result.objects[on_turntable] == NOISE).mean() > 0.99


def test_a_part_painted_mostly_in_the_backdrops_colour_comes_back_whole(monkeypatch):
    # A box nine tenths green: its own colour is left in two 5 mm strips 1.5 cm apart, together under 5 % of the
    # largest part (a cylinder of its own colour all over), so they are no object on their own.
    bands = [
        ColourBand(axis=0, lo=-0.08 + lo, hi=-0.08 + hi, colour=GREEN)  # x across the box, centred at x = -8 cm
        for lo, hi in [(-0.031, -0.0125), (-0.0075, 0.0075), (0.0125, 0.031)]
    ]
    painted_box = SceneObject(
        "painted", "object", (0.8, 0.2, 0.1), [Box((-0.08, 0.0, 0.03), (0.03, 0.03, 0.03))], bands
    )
    plain = SceneObject("plain", "object", (0.15, 0.25, 0.8), [Cylinder((0.09, 0.0, 0.06), 0.05, 0.06)])
    truth = _cloud(_scene([painted_box, plain]), seed=5)
    on_box = truth.label == 3
    painted = np.all(np.isclose(truth.scene.objects[2].albedo(truth.surface[on_box]), GREEN), axis=1)
    assert painted.mean() > 0.85
    assert (~painted).sum() < 0.05 * (truth.label == 4).sum()
    clear = truth.cloud.xyz[:, 2] > 0.002  # scored above 2 σ of the floor's noise (see the feet rule)
    import nerftwin.isolate.pipeline as pipeline

    for config in (IsolateConfig(**WHOLE_GREEN), IsolateConfig()):  # every shade of the green as backdrop; auto HSV
        result = isolate_objects(truth.cloud.xyz, truth.cloud.rgb, config)
        score = score_isolation(result.objects, truth, keep=clear)
        assert score["count_ok"] and score["worst_precision"] >= 0.98 and score["worst_recall"] >= 0.98, score
    with monkeypatch.context() as patch:
        patch.setattr(pipeline, "painted_anchors", lambda xyz, labels, anchors, *args: anchors)
        result = isolate_objects(truth.cloud.xyz, truth.cloud.rgb, IsolateConfig(**WHOLE_GREEN))
    assert score_isolation(result.objects, truth)["objects"]["painted"]["n_objects"] == 0  # lost without it
