import json
from dataclasses import replace

import numpy as np
import pytest

from nerftwin.cameras import Cameras, look_at
from nerftwin.errors import InputError
from nerftwin.io.images import read_image, write_image
from nerftwin.io.llff import llff_to_opengl, read_llff
from nerftwin.io.transforms import read_transforms
from nerftwin.scene.dataset import load_dataset
from nerftwin.scene.rays import camera_rays
from nerftwin.synthetic import build_scene, camera_path
from nerftwin.synthetic.formats import (
    EXTENT_RANGE,
    FORMATS,
    SIZE_RANGE,
    VIEWS_RANGE,
    capture_cameras,
    capture_path,
    capture_scene,
    instant_ngp_params,
    llff_near_far,
    opengl_to_llff,
    path_center,
    random_capture,
    write_capture,
    write_instant_ngp,
    write_llff,
    write_random_capture,
)
from nerftwin.synthetic.scene import ColourBand
from nerftwin.synthetic.similarity import scale_band, scale_cameras, scale_scene, scene_extent

# (seed, layout override): both scene kinds, both layouts; the Blender tabletop orbit sees the sky
CASES = {"blender": (1, "orbit"), "llff": (0, None), "instant_ngp": (1, None), "nerfstudio": (2, None)}
SIZE, VIEWS = 20, 6


@pytest.fixture(scope="module")
def captures(tmp_path_factory):
    out = tmp_path_factory.mktemp("formats")
    return {
        fmt: write_random_capture(out / fmt, seed, fmt, size=SIZE, views=VIEWS, layout=layout, supersample=1)
        for fmt, (seed, layout) in CASES.items()
    }


def _labels(root, i):
    return (read_image(root / "gt" / "labels" / f"frame_{i:05d}.png")[:, :, 0] * 65535).round().astype(int)


def _gt_cameras(root):
    gt = np.load(root / "gt" / "cameras.npz")
    return gt, [str(n) for n in gt["image_names"]]


@pytest.mark.parametrize("fmt", FORMATS)
def test_each_format_loads_back_to_the_true_cameras(captures, fmt):
    result = captures[fmt]
    root = result.root
    ds = load_dataset(root)
    gt, names = _gt_cameras(root)
    assert len(ds) == VIEWS and set(ds.image_paths) == {root / n for n in names}
    order = [names.index(p.relative_to(root).as_posix()) for p in ds.image_paths]
    np.testing.assert_allclose(ds.cameras.c2w, gt["c2w"][order], atol=1e-5)
    np.testing.assert_allclose(result.cameras.c2w, gt["c2w"], atol=1e-12)
    np.testing.assert_allclose(ds.cameras.fx, gt["fx"][order], rtol=1e-6)
    np.testing.assert_allclose(ds.cameras.fy, gt["fy"][order], rtol=1e-6)
    assert (ds.cameras.width == SIZE).all() and (ds.cameras.height == SIZE).all()
    assert ds.format == {"blender": "blender", "llff": "llff"}.get(fmt, "nerfstudio")
    assert ds.image(1).shape == (SIZE, SIZE, 3)


def test_gt_scene_json_holds_the_true_box_and_the_tight_extent(captures):
    for fmt, result in captures.items():
        info = json.loads((result.root / "gt" / "scene.json").read_text())
        spec = result.spec
        scene = capture_scene(spec)
        assert info["format"] == fmt and info["capture"]["seed"] == spec.seed
        np.testing.assert_allclose(info["scene_box"], scene.scene_box)
        np.testing.assert_allclose(info["extent"], scene_extent(scene))
        extent = np.asarray(info["extent"])
        assert (extent[0] >= np.asarray(info["scene_box"])[0] - 1e-9).all()
        assert (extent[1] <= np.asarray(info["scene_box"])[1] + 1e-9).all()
        assert np.isclose((extent[1] - extent[0]).max(), spec.extent_m, rtol=1e-9)
        assert (result.root / "gt" / "points.ply").is_file() and (result.root / "gt" / "depth.npz").is_file()


def test_blender_is_plain_rgba_with_label_alpha_and_no_scene_box(captures):
    root = captures["blender"].root
    assert not (root / "transforms.json").exists()
    for split in ("train", "val", "test"):
        text = (root / f"transforms_{split}.json").read_text()
        assert "scene_box" not in text and "aabb_scale" not in text
        assert set(json.loads(text)) == {"camera_angle_x", "frames"}
    both = set()
    for i in range(VIEWS):
        image = read_image(root / "images" / f"frame_{i:05d}.png")
        assert image.shape == (SIZE, SIZE, 4)
        np.testing.assert_array_equal(image[:, :, 3] > 0.5, _labels(root, i) > 0)
        assert set(np.unique(image[:, :, 3]).tolist()) <= {0.0, 1.0}
        both |= set(np.unique(image[:, :, 3]).tolist())
    assert both == {0.0, 1.0}  # the orbit sees the sky over the wall


def test_llff_bounds_hold_every_rendered_depth_and_images_sort_in_order(captures):
    root = captures["llff"].root
    llff = read_llff(root)
    depth = np.load(root / "gt" / "depth.npz")["depth"]
    assert [p.name for p in llff.image_paths] == [f"frame_{i:05d}.png" for i in range(VIEWS)]
    for i in range(VIEWS):
        z = depth[i][np.isfinite(depth[i])]
        assert len(z) and llff.bounds[i, 0] <= z.min() and z.max() <= llff.bounds[i, 1]
        assert llff.bounds[i, 0] > 0.85 * z.min() and llff.bounds[i, 1] < 1.15 * z.max()  # tight: 0.9 min, 1.1 max
    np.testing.assert_allclose(load_dataset(root).near_far, llff.bounds)


def test_instant_ngp_box_holds_the_extent_without_a_scene_box_key(captures):
    result = captures["instant_ngp"]
    raw = json.loads((result.root / "transforms.json").read_text())
    assert "scene_box" not in raw and {"aabb_scale", "scale", "offset", "camera_angle_x", "fl_x", "w"} <= set(raw)
    assert raw["aabb_scale"] == result.spec.aabb_scale
    box = read_transforms(result.root / "transforms.json").scene_box
    assert box is not None
    assert (box[0] <= result.extent[0]).all() and (result.extent[1] <= box[1]).all()
    assert (box[0] <= result.scene_box[0]).all() and (result.scene_box[1] <= box[1]).all()
    np.testing.assert_allclose(load_dataset(result.root).scene_box, box)


def test_nerfstudio_has_splits_and_no_scene_box(captures):
    root = captures["nerfstudio"].root
    raw = json.loads((root / "transforms.json").read_text())
    assert "scene_box" not in raw and "aabb_scale" not in raw
    ds = load_dataset(root)
    assert ds.scene_box is None and ds.split("test").tolist() == [0]


def test_write_llff_round_trips_c2w_and_focal_and_copies_images_in_order(tmp_path):
    cams = camera_path("object", 3, 16)
    cams = Cameras(cams.c2w, 20.5, 20.5, 8.0, 8.0, 16, 16)
    sources = []
    for i, name in enumerate(["c.png", "a.png", "b.png"]):  # names that sort against camera order
        sources.append(write_image(tmp_path / "src" / name, np.full((16, 16, 3), i / 3.0)))
    bounds = np.array([[0.5, 2.0], [0.6, 2.1], [0.7, 2.2]])
    write_llff(tmp_path / "llff", cams, sources, bounds)
    llff = read_llff(tmp_path / "llff")
    np.testing.assert_allclose(llff.cameras.c2w, cams.c2w, atol=1e-6)
    np.testing.assert_allclose(llff.cameras.fx, 20.5, atol=1e-6)
    np.testing.assert_allclose(llff.bounds, bounds)
    for i, path in enumerate(llff.image_paths):
        assert np.allclose(read_image(path), i / 3.0, atol=1 / 255)
    # the inverse of io.llff's conversion, hand-checked on the identity: down = -y, right = x
    np.testing.assert_allclose(opengl_to_llff(np.eye(4)[None])[0], [[0, 1, 0, 0], [-1, 0, 0, 0], [0, 0, 1, 0]])
    np.testing.assert_allclose(llff_to_opengl(opengl_to_llff(cams.c2w)), cams.c2w[:, :3], atol=1e-15)


def test_write_llff_errors(tmp_path):
    cams = camera_path("object", 2, 16)
    image = write_image(tmp_path / "x.png", np.zeros((16, 16, 3)))
    ok = np.array([[1.0, 2.0], [1.0, 2.0]])
    with pytest.raises(InputError, match="square pixels"):
        write_llff(tmp_path / "a", Cameras(cams.c2w, 10.0, 11.0, 8.0, 8.0, 16, 16), [image, image], ok)
    with pytest.raises(InputError, match="principal point"):
        write_llff(tmp_path / "a", Cameras(cams.c2w, 10.0, 10.0, 7.0, 8.0, 16, 16), [image, image], ok)
    with pytest.raises(InputError, match="near"):
        write_llff(tmp_path / "a", cams, [image, image], np.array([[2.0, 1.0], [1.0, 2.0]]))
    with pytest.raises(InputError, match="images for"):
        write_llff(tmp_path / "a", cams, [image], ok)
    write_image(tmp_path / "b" / "images" / "stray.png", np.zeros((16, 16, 3)))
    with pytest.raises(InputError, match="other images"):
        write_llff(tmp_path / "b", cams, [image, image], ok)


def test_llff_near_far_by_hand():
    depth = np.array([[[1.0, 2.0], [np.inf, 4.0]], [[np.inf, np.inf], [np.inf, np.inf]]])
    # image 0: 0.9 * 1 and 1.1 * 4; image 1 sees nothing and takes all images' bounds
    np.testing.assert_allclose(llff_near_far(depth), [[0.9, 4.4], [0.9, 4.4]])
    with pytest.raises(InputError, match="no view"):
        llff_near_far(np.full((1, 2, 2), np.inf))


def test_instant_ngp_params_by_hand_and_errors(tmp_path):
    box = np.array([[0.0, 0.0, 0.0], [2.0, 1.0, 1.0]])
    scale, offset = instant_ngp_params(box)
    assert np.isclose(scale, 1 / 2.2)
    np.testing.assert_allclose(offset, 0.5 - np.array([1.0, 0.5, 0.5]) / 2.2)
    cams = camera_path("object", 2, 16)
    with pytest.raises(InputError, match="power of two"):
        write_instant_ngp(tmp_path / "t.json", cams, ["a.png", "b.png"], 3, scale, offset)
    write_instant_ngp(tmp_path / "t.json", cams, ["a.png", "b.png"], 4, scale, offset)
    read = json.loads((tmp_path / "t.json").read_text())
    assert read["aabb_scale"] == 4 and np.allclose(read["offset"], offset)


def test_scaled_scene_depth_scales_by_the_factor():
    scene = build_scene("tabletop", texture=True)
    cams = camera_path("tabletop", 3, 16)
    factor = 2.7
    big, big_cams = scale_scene(scene, factor), scale_cameras(cams, factor)
    np.testing.assert_allclose(big.scene_box, factor * scene.scene_box)
    np.testing.assert_allclose(scene_extent(big), factor * scene_extent(scene))
    for i in range(3):
        a, b = scene.render(cams, i, supersample=1), big.render(big_cams, i, supersample=1)
        np.testing.assert_array_equal(a["label"], b["label"])
        hit = np.isfinite(a["depth"])
        assert hit.any() and (np.isfinite(b["depth"]) == hit).all()
        np.testing.assert_allclose(b["depth"][hit], factor * a["depth"][hit], rtol=1e-5)
        np.testing.assert_allclose(b["rgb"], a["rgb"], atol=1e-4)  # texture cell scaled with the scene


def test_spec_scale_and_offset_scale_the_rendered_depth():
    spec = random_capture(4)
    unit = replace(spec, scale=1.0, offset=(0.0, 0.0, 0.0))
    a_scene, b_scene = capture_scene(unit), capture_scene(spec)
    a_cams, b_cams = capture_cameras(unit, size=12, views=3), capture_cameras(spec, size=12, views=3)
    for i in range(3):
        a, b = a_scene.render(a_cams, i, supersample=1)["depth"], b_scene.render(b_cams, i, supersample=1)["depth"]
        hit = np.isfinite(a)
        assert hit.any()
        np.testing.assert_allclose(b[hit], spec.scale * a[hit], rtol=1e-5)


def test_scale_band_by_hand():
    band = scale_band(ColourBand(axis=2, lo=0.05, hi=0.07, colour=(0, 1, 0)), 2.0, (0.0, 0.0, 1.0))
    assert np.isclose(band.lo, 1.1) and np.isclose(band.hi, 1.14)
    stripe = ColourBand(axis=2, lo=0.0, hi=1.0, colour=(0, 1, 0), direction=(0.6, 0.8, 0.0))
    tilted = scale_band(stripe, 3.0, (1.0, 1.0, 5.0))
    assert np.isclose(tilted.lo, 1.4) and np.isclose(tilted.hi, 4.4)  # 3 * lo + offset · direction
    with pytest.raises(InputError):
        scale_scene(build_scene("object"), -1.0)
    marked = build_scene("tabletop", marker=0.05)
    decal = scale_scene(marked, 2.0).objects[-1]
    assert np.isclose(decal.half, 2.0 * marked.objects[-1].half)
    np.testing.assert_allclose(decal.center, 2.0 * np.asarray(marked.objects[-1].center))


def test_random_family_draws_in_range_over_many_seeds():
    specs = [random_capture(seed) for seed in range(150)]
    assert random_capture(7) == random_capture(7)
    assert {s.scene for s in specs} == {"tabletop", "object"} and {s.layout for s in specs} == {"orbit", "forward"}
    sizes, views = np.array([s.size for s in specs]), np.array([s.views for s in specs])
    assert sizes.min() >= SIZE_RANGE[0] and sizes.max() <= SIZE_RANGE[1] and sizes.max() - sizes.min() > 200
    assert views.min() >= VIEWS_RANGE[0] and views.max() <= VIEWS_RANGE[1]
    extents = []
    for spec in specs[:40]:
        box = scene_extent(capture_scene(spec))
        extents.append((box[1] - box[0]).max())
        assert np.isclose(extents[-1], spec.extent_m)
    all_extents = np.array([s.extent_m for s in specs])
    assert all_extents.min() >= EXTENT_RANGE[0] and all_extents.max() <= EXTENT_RANGE[1]
    assert all_extents.min() < 0.3 and all_extents.max() > 2.0  # the whole range is drawn
    offsets = np.array([s.offset for s in specs])
    assert np.abs(offsets).max() > 0.5 and len({s.jitter for s in specs if s.scene == "tabletop"}) > 1


def _directions(cams):
    return -cams.c2w[:, :3, 2]


@pytest.mark.parametrize("name", ["tabletop", "object"])
def test_forward_facing_cameras_look_one_way_from_a_small_plane(name):
    cams = capture_path(name, 40, 16, "forward")
    d = _directions(cams)
    mean = d.mean(axis=0) / np.linalg.norm(d.mean(axis=0))
    assert np.degrees(np.arccos(np.clip(d @ mean, -1, 1))).max() < 20.0
    centres = cams.centers - cams.centers.mean(axis=0)
    distance = np.linalg.norm(cams.centers.mean(axis=0) - path_center(name, "forward"))
    assert np.linalg.norm(centres, axis=1).max() < 0.3 * distance  # a small disc of eyes ...
    assert np.abs(centres @ mean).max() < 0.1 * distance  # ... nearly a plane facing the scene
    orbit = _directions(capture_path(name, 40, 16, "orbit"))
    assert np.degrees(np.arccos(np.clip(orbit @ mean, -1, 1))).max() > 90.0
    with pytest.raises(InputError, match="forward-facing"):
        capture_path("room", 4, 16, "forward")


def test_forward_capture_keeps_the_scene_in_view():
    spec = replace(random_capture(1), layout="forward", views=8, size=24)
    scene, cams = capture_scene(spec), capture_cameras(spec)
    for i in range(len(cams)):
        o, d = camera_rays(cams, i)
        _, label, _ = scene.cast(o, d)
        assert (label > 2).mean() > 0.05  # the tabletop's objects (labels 3+) fill part of every view


def test_write_capture_plain_blender_of_a_builtin_scene_and_format_errors(tmp_path):
    result = write_capture("object", tmp_path / "obj", "blender", size=12, views=3, supersample=1)
    assert not (result.root / "transforms.json").exists()
    ds = load_dataset(result.root)
    np.testing.assert_allclose(
        ds.cameras.c2w[np.argsort([p.name for p in ds.image_paths])], camera_path("object", 3, 12).c2w, atol=1e-5
    )
    assert ds.alpha(0) is not None
    with pytest.raises(InputError, match="already holds"):
        write_capture("object", tmp_path / "obj", "nerfstudio", size=12, views=3)
    with pytest.raises(InputError, match="format"):
        write_capture("object", tmp_path / "x", "colmap", size=12, views=3)
    with pytest.raises(InputError, match="layout"):
        write_capture("object", tmp_path / "y", "llff", layout="spiral", size=12, views=3)


def test_look_at_sanity_for_forward_paths():
    # every forward-facing camera looks at the path's target: it projects to the image centre
    cams = capture_path("object", 5, 16, "forward")
    for i in range(5):
        np.testing.assert_allclose(cams.c2w[i], look_at(cams.centers[i], np.zeros(3)), atol=1e-12)


def test_synth_cli_writes_other_formats(tmp_path):
    """``nerftwin synth --format llff --layout forward`` writes an LLFF folder that loads as forward-facing."""
    from typer.testing import CliRunner

    from nerftwin.cli import app
    from nerftwin.scene.bounds import camera_layout
    from nerftwin.scene.dataset import load_dataset

    result = CliRunner().invoke(
        app,
        [
            "synth",
            "object",
            "-o",
            str(tmp_path / "ff"),
            "--format",
            "llff",
            "--layout",
            "forward",
            "--size",
            "16",
            "--views",
            "6",
            "--supersample",
            "1",
        ],
    )
    assert result.exit_code == 0, result.output
    dataset = load_dataset(tmp_path / "ff")
    assert dataset.format == "llff" and len(dataset) == 6 and camera_layout(dataset.cameras) == "forward"
    bad = CliRunner().invoke(app, ["synth", "object", "-o", str(tmp_path / "bad"), "--format", "bogus"])
    assert bad.exit_code == 1 and "--format must be nerftwin or one of" in str(bad.exception)
