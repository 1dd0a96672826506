"""DBSCAN (exact and voxel), the outlier test and object selection (nerftwin.isolate.cluster)."""

import numpy as np
import pytest
from sklearn.metrics import adjusted_rand_score

from nerftwin.errors import InputError
from nerftwin.isolate.cluster import (
    NOISE,
    cluster_sizes,
    dbscan,
    dbscan_reference,
    local_outliers,
    mean_neighbours,
    object_threshold,
    select_objects,
    voxel_downsample,
)
from nerftwin.isolate.colour import auto_hsv_range, hsv_background_mask
from nerftwin.synthetic.clouds import tabletop_cloud


def _same_partition(a: np.ndarray, b: np.ndarray) -> bool:
    """Equal up to renaming the clusters (noise must match exactly)."""
    if not np.array_equal(a == NOISE, b == NOISE):
        return False
    pairs = set(zip(a[a != NOISE].tolist(), b[b != NOISE].tolist()))
    return len(pairs) == len(set(a[a != NOISE].tolist())) == len(set(b[b != NOISE].tolist()))


def _blobs(seed: int = 0) -> np.ndarray:
    """Three dense blobs 0.3 apart (σ 1 cm) and 30 scattered points."""
    rng = np.random.default_rng(seed)
    centres = np.array([[0.0, 0.0, 0.0], [0.3, 0.0, 0.0], [0.0, 0.3, 0.1]])
    blobs = [c + rng.normal(0, 0.01, size=(n, 3)) for c, n in zip(centres, (800, 500, 300))]
    scatter = rng.uniform(-1.0, 1.0, size=(30, 3)) + np.array([0, 0, 2.0])
    return np.concatenate(blobs + [scatter])


def test_reference_hand_example():
    # two groups of three points 1 cm apart and one far point; ε = 1.5 cm, MinPts = 3 (itself included)
    xyz = np.array(
        [[0, 0, 0], [0.01, 0, 0], [0.02, 0, 0], [1, 0, 0], [1.01, 0, 0], [1.02, 0, 0], [5, 0, 0]], dtype=float
    )
    np.testing.assert_array_equal(dbscan_reference(xyz, 0.015, 3), [0, 0, 0, 1, 1, 1, NOISE])
    np.testing.assert_array_equal(dbscan(xyz, 0.015, 3), [0, 0, 0, 1, 1, 1, NOISE])
    # MinPts 4: no point has four neighbours, everything is noise
    assert (dbscan_reference(xyz, 0.015, 4) == NOISE).all()


def test_voxel_downsample_hand_example():
    xyz = np.array([[0.0, 0.0, 0.0], [0.4, 0.0, 0.0], [1.2, 0.0, 0.0], [0.1, 0.2, 0.3]])
    centroids, counts, inverse = voxel_downsample(xyz, 1.0)
    np.testing.assert_array_equal(counts, [3, 1])
    np.testing.assert_array_equal(inverse, [0, 0, 1, 0])
    np.testing.assert_allclose(centroids, [[0.5 / 3, 0.2 / 3, 0.1], [1.2, 0.0, 0.0]])


def test_voxels_agree_with_sklearn_on_blobs():
    xyz = _blobs()
    ref = dbscan_reference(xyz, 0.02, 10)
    assert ref.max() == 2
    for voxel in (0.005, 0.01):
        assert _same_partition(dbscan(xyz, 0.02, 10, voxel=voxel), ref)


def test_voxels_agree_with_sklearn_on_the_tabletop():
    cloud = tabletop_cloud(n_points=40_000, seed=3).cloud
    xyz = cloud.xyz[~hsv_background_mask(cloud.rgb, auto_hsv_range(cloud.rgb))]
    ref = dbscan_reference(xyz, 0.02, 10)
    fast = dbscan(xyz, 0.02, 10, voxel=0.005)
    assert adjusted_rand_score(ref, fast) > 0.99
    big = lambda labels: sorted(s for s in cluster_sizes(labels) if s >= 100)  # noqa: E731
    ref_sizes, fast_sizes = big(ref), big(fast)
    assert len(ref_sizes) == len(fast_sizes) == 4
    np.testing.assert_allclose(fast_sizes, ref_sizes, rtol=0.01)


def test_auto_uses_voxels_over_the_memory_budget_and_still_agrees():
    from nerftwin.isolate.cluster import _neighbourhood_bytes

    xyz = _blobs(1)
    exact = _neighbourhood_bytes(len(xyz), mean_neighbours(xyz, 0.02))
    centroids, _, _ = voxel_downsample(xyz, 0.005)
    voxels = _neighbourhood_bytes(len(centroids), mean_neighbours(centroids, 0.02))
    assert voxels < exact / 2
    # a budget between the two forces ε/4 voxels; the clusters do not change
    budget = (voxels + exact) / 2
    assert _same_partition(dbscan(xyz, 0.02, 10, memory_budget=budget), dbscan(xyz, 0.02, 10, voxel=0.005))
    assert _same_partition(dbscan(xyz, 0.02, 10, memory_budget=budget), dbscan_reference(xyz, 0.02, 10))


def test_dbscan_empty_and_errors():
    assert dbscan(np.zeros((0, 3)), 0.02, 10).shape == (0,)
    xyz = np.zeros((5, 3))
    for eps in (0.0, -0.1):
        with pytest.raises(InputError, match="eps must be positive"):
            dbscan(xyz, eps, 10)
    with pytest.raises(InputError, match="min_points"):
        dbscan(xyz, 0.02, 0)
    with pytest.raises(InputError, match="NaN"):
        dbscan(np.array([[np.nan, 0, 0]]), 0.02, 1)
    with pytest.raises(InputError, match="shape"):
        dbscan(np.zeros((5, 2)), 0.02, 1)
    with pytest.raises(InputError, match="voxel"):
        dbscan(xyz, 0.02, 1, voxel=-1.0)


def test_local_outliers_flag_a_bridge_between_two_surfaces():
    # two parallel 10 × 10 cm plates 3 cm apart (2 mm spacing) and one point half-way between
    g = np.arange(0.0, 0.1, 0.002)
    plate = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    a = np.column_stack([plate, np.zeros(len(plate))])
    b = np.column_stack([plate, np.full(len(plate), 0.03)])
    bridge = np.array([[0.05, 0.05, 0.015]])
    xyz = np.concatenate([a, b, bridge])
    # plain DBSCAN joins the plates through the bridge (it has ≥ 10 points within 2 cm on both sides)
    assert dbscan_reference(xyz, 0.02, 10)[[0, len(a), -1]].tolist() == [0, 0, 0]
    flagged = local_outliers(xyz)
    assert flagged[-1] and not flagged[:-1].any()
    labels = dbscan_reference(xyz[~flagged], 0.02, 10)
    assert labels.max() == 1 and labels[0] != labels[len(a)]


def test_local_outliers_off_and_errors():
    xyz = _blobs()
    assert not local_outliers(xyz, factor=0).any()
    assert not local_outliers(xyz[:5], neighbours=10).any()
    with pytest.raises(InputError):
        local_outliers(xyz, neighbours=0)
    with pytest.raises(InputError):
        local_outliers(xyz, factor=-1)


def test_select_objects_by_size():
    labels = np.array([2, 2, 2, 0, 0, 1, 1, 1, 1, NOISE, 3])  # sizes: 0 → 2, 1 → 4, 2 → 3, 3 → 1
    np.testing.assert_array_equal(cluster_sizes(labels), [2, 4, 3, 1])
    np.testing.assert_array_equal(select_objects(labels, 2), [1, 1, 1, 2, 2, 0, 0, 0, 0, NOISE, NOISE])
    np.testing.assert_array_equal(select_objects(labels, 3), [1, 1, 1, NOISE, NOISE, 0, 0, 0, 0, NOISE, NOISE])
    np.testing.assert_array_equal(select_objects(labels, 1, "largest"), [NOISE] * 5 + [0] * 4 + [NOISE] * 2)
    assert select_objects(labels, 1, "2").max() == 1 and select_objects(labels, 1, 3).max() == 2
    assert (select_objects(np.full(4, NOISE), 0) == NOISE).all()


def test_automatic_object_threshold_is_five_percent_of_the_largest():
    assert object_threshold(np.array([1000, 60, 40])) == 50
    assert object_threshold(np.array([1000, 60, 40]), 45) == 45
    labels = np.concatenate([np.zeros(1000, int), np.ones(60, int), np.full(40, 2)])
    assert select_objects(labels).max() == 1  # the 40-point fragment is dropped


@pytest.mark.parametrize("objects", ["none", "0", "-2", 0, "1.5"])
def test_select_objects_errors(objects):
    with pytest.raises(InputError, match="'all', 'largest' or a positive number"):
        select_objects(np.zeros(3, int), 0, objects)


def test_select_objects_negative_threshold():
    with pytest.raises(InputError, match="min_object_points"):
        select_objects(np.zeros(3, int), -1)
