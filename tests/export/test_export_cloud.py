import numpy as np
import pytest
from scipy.spatial import cKDTree

from nerftwin.errors import InputError
from nerftwin.export.pointcloud import (
    CloudConfig,
    bbox_mask,
    cloud_from_views,
    estimate_normals,
    obb_mask,
    radius_inliers,
    statistical_inliers,
)
from nerftwin.scene.rays import camera_rays, pixel_centres, pixel_grid
from nerftwin.synthetic import build_scene, camera_path


def _exact_render(scene, cameras):
    """A perfect 'field': exact distances along unit rays, opacity 1 where a surface is hit."""

    def render(i, pixels):
        o, d = camera_rays(
            cameras, i, None if pixels is None else pixel_centres(int(cameras.width[i]), int(cameras.height[i]), pixels)
        )
        t, label, _ = scene.cast(o, d)
        hit = label > 0
        rgb = np.zeros((len(t), 3))
        rgb[hit] = scene.albedo(o[hit] + d[hit] * t[hit, None], label[hit])
        depth = np.where(hit, t, np.inf)
        spread = np.where(hit, 2.0 * t / float(cameras.fx[i]), 0.0)  # a sharp surface: two pixel footprints
        return {
            "rgb": rgb,
            "depth": depth,
            "depth_median": depth,
            "depth_spread": spread,
            "accumulation": hit.astype(float),
        }

    return render


def _hazy_render(scene, cameras, blur: float = 1.0):
    """The exact render with every 20th opaque pixel's point moved 10 cm nearer the camera and its
    weight smeared over 60 footprints (a painted haze); ``blur`` scales every spread (a blurrier field)."""
    exact = _exact_render(scene, cameras)

    def render(i, pixels):
        out = dict(exact(i, pixels))
        hit = np.flatnonzero(out["accumulation"] > 0)
        haze = hit[::20]
        out["depth_median"] = out["depth_median"].copy()
        out["depth_median"][haze] -= 0.1
        out["depth_spread"] = out["depth_spread"].copy()
        out["depth_spread"][haze] *= 30.0
        out["depth_spread"] = out["depth_spread"] * blur
        return out

    return render


def test_spread_filter_drops_haze_and_judges_a_blurrier_field_by_its_own_sharpness():
    scene = build_scene("object")
    cams = camera_path("object", 6, 48)
    truth = cKDTree(scene.sample_surfaces(1_000_000.0, np.random.default_rng(0))["xyz"])
    for blur in (1.0, 10.0):
        render = _hazy_render(scene, cams, blur)
        cloud, _, counts = cloud_from_views(render, cams, np.arange(6), CloudConfig(outliers="none"))
        dist, _ = truth.query(cloud.xyz)
        assert (dist < 0.01).all()  # every hazy point is gone …
        assert 0.94 < counts["sharp"] / counts["cropped"] < 0.96  # … and only they (1 in 20)
    kept, _, counts = cloud_from_views(
        _hazy_render(scene, cams), cams, np.arange(6), CloudConfig(outliers="none", spread_ratio=0.0)
    )
    assert counts["sharp"] == counts["cropped"] and (truth.query(kept.xyz)[0] > 0.05).mean() > 0.04
    with pytest.raises(InputError, match="spread-ratio"):
        CloudConfig(spread_ratio=-1.0)


def test_cloud_from_exact_depth_lies_on_the_surfaces():
    scene = build_scene("object")
    cams = camera_path("object", 6, 48)
    cloud, eyes, counts = cloud_from_views(_exact_render(scene, cams), cams, np.arange(6), CloudConfig(outliers="none"))
    truth = scene.sample_surfaces(1_000_000.0, np.random.default_rng(0))["xyz"]
    dist, _ = cKDTree(truth).query(cloud.xyz)
    assert np.quantile(dist, 0.99) < 0.002
    assert counts["kept"] == counts["accumulated"] > 500
    normals = estimate_normals(cloud.xyz.astype(float), eyes.astype(float))
    towards = np.einsum("ij,ij->i", normals, eyes - cloud.xyz) > 0
    assert towards.all()


def test_crops_and_caps():
    scene = build_scene("object")
    cams = camera_path("object", 4, 40)
    render = _exact_render(scene, cams)
    box = (np.array([0.0, -1.0, -1.0]), np.array([1.0, 1.0, 1.0]))
    cloud, _, _ = cloud_from_views(render, cams, np.arange(4), CloudConfig(outliers="none", num_points=100), bbox=box)
    assert len(cloud) == 100 and (cloud.xyz[:, 0] >= 0).all()
    with pytest.raises(InputError, match="no point survived"):
        cloud_from_views(
            render, cams, np.arange(4), CloudConfig(outliers="none"), bbox=(np.full(3, 5.0), np.full(3, 6.0))
        )


def test_pixel_centres_are_the_grid_rows():
    numbers = np.array([0, 4, 5, 19, 7])
    np.testing.assert_array_equal(pixel_centres(5, 4, numbers), pixel_grid(5, 4)[numbers])
    np.testing.assert_array_equal(pixel_centres(5, 4, np.array([6])), [[1.5, 1.5]])  # row 1, column 1


def test_masks_hand_checked():
    xyz = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.9, 0.1, 0.0]])
    assert bbox_mask(xyz, np.full(3, -1.0), np.full(3, 1.0)).tolist() == [True, False, True]
    with pytest.raises(InputError):
        bbox_mask(xyz, np.ones(3), np.zeros(3))
    # a 2 × 0.2 × 0.2 box turned 90° about z covers the y axis, not the x axis
    inside = obb_mask(
        np.array([[0.0, 0.9, 0.0], [0.9, 0.0, 0.0]]), np.zeros(3), np.array([0.0, 0.0, 90.0]), np.array([2.0, 0.2, 0.2])
    )
    assert inside.tolist() == [True, False]


def test_outlier_filters_remove_floaters_and_keep_the_surface():
    rng = np.random.default_rng(0)
    surface = np.c_[rng.uniform(0, 1, (5000, 2)), np.zeros(5000)]
    floaters = rng.uniform(-1, 2, (50, 3)) + np.array([0, 0, 0.5])
    xyz = np.concatenate([surface, floaters])
    for keep in (statistical_inliers(xyz, 16, 2.0), radius_inliers(xyz, None, 8)):
        assert keep[:5000].mean() > 0.95  # the radius filter trims a little of the square's rim
        assert keep[5000:].mean() < 0.1


def test_footprint_filter_keeps_a_far_sparse_surface():
    """Back-projected pixels are sparser where the surface is far: measured in pixel footprints, the
    std filter keeps a far plane sampled at its footprint and still drops floaters near the camera."""
    rng = np.random.default_rng(1)
    focal = 100.0

    def plane(distance: float, n: int) -> np.ndarray:  # a pixel grid's back-projection at that distance
        side = int(np.sqrt(n))
        u = (np.arange(side) - side / 2) * distance / focal
        gx, gy = np.meshgrid(u, u)
        return np.c_[gx.ravel(), gy.ravel(), np.full(side * side, distance)]

    near, far = plane(1.0, 4900), plane(6.0, 900)  # spacing 1 cm and 6 cm; the far one a minority, as in a capture
    floaters = np.c_[rng.uniform(-0.3, 0.3, (40, 2)), rng.uniform(0.4, 0.9, 40)]
    xyz = np.concatenate([near, far, floaters])
    footprint = xyz[:, 2] / focal  # camera at the origin
    plain = statistical_inliers(xyz, 16, 1.0)
    scaled = statistical_inliers(xyz, 16, 1.0, footprint)
    n, m = len(near), len(near) + len(far)
    assert plain[n:m].mean() < 0.05  # the plain filter throws the far plane away
    assert scaled[:m].mean() > 0.97 and scaled[m:].mean() < 0.2


def test_few_points_render_a_share_of_the_pixels():
    """Asking for fewer points than the views hold renders only a random share of the pixels,
    sized by a probe so that about OVERSAMPLE · num_points survive, and the points stay exact."""
    from nerftwin.export.pointcloud import OVERSAMPLE, PROBE_RAYS

    scene = build_scene("object")
    cams = camera_path("object", 12, 96)
    render = _exact_render(scene, cams)
    calls = []
    counting = lambda i, pixels: calls.append(96 * 96 if pixels is None else len(pixels)) or render(i, pixels)  # noqa: E731
    full, _, full_counts = cloud_from_views(render, cams, np.arange(12), CloudConfig(outliers="none"))
    opaque = full_counts["accumulated"] / full_counts["pixels"]
    cloud, _, counts = cloud_from_views(counting, cams, np.arange(12), CloudConfig(outliers="none", num_points=5000))
    assert counts["pixels"] == 12 * 96 * 96
    expected = OVERSAMPLE * 5000 / opaque  # pixels the probe should ask for
    assert 0.7 * expected < counts["rendered"] < 1.3 * expected
    assert sum(calls) - counts["rendered"] == pytest.approx(PROBE_RAYS, rel=0.01)
    assert len(cloud) == 5000
    truth = scene.sample_surfaces(1_000_000.0, np.random.default_rng(0))["xyz"]
    assert np.quantile(cKDTree(truth).query(cloud.xyz)[0], 0.99) < 0.002
