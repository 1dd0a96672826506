"""Ray bounds, stratified samples and importance resampling (with a slow reference)."""

import numpy as np
import pytest
import torch
from engine_fixtures import one_thread  # noqa: F401 (autouse fixture)

from nerftwin.errors import InputError
from nerftwin.render.frame import SceneFrame, make_frame
from nerftwin.render.samplers import (
    bin_edges,
    filter_weights,
    invert_cdf,
    merge_samples,
    ray_aabb,
    sample_deltas,
    sample_pdf,
    sample_pdf_reference,
    stratified_samples,
)


def test_ray_aabb_by_hand():
    o = torch.tensor([[-2.0, 0.0, 0.0], [0.0, 0.0, 0.0], [-2.0, 5.0, 0.0], [-2.0, 0.0, 0.0]])
    d = torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
    enter, exit_ = ray_aabb(o, d, -torch.ones(3), torch.ones(3))
    assert torch.allclose(enter[:2], torch.tensor([1.0, 0.0])) and torch.allclose(exit_[:2], torch.tensor([3.0, 1.0]))
    assert exit_[2] <= enter[2] and exit_[3] <= enter[3]  # misses: beside the box, pointing away


def test_stratified_midpoints_jitter_and_disparity():
    near, far = torch.tensor([1.0, 2.0]), torch.tensor([3.0, 6.0])
    t = stratified_samples(near, far, 4)
    assert torch.allclose(t[0], torch.tensor([1.25, 1.75, 2.25, 2.75]))
    g = torch.Generator().manual_seed(0)
    tj = stratified_samples(near, far, 4, perturb=True, generator=g)
    edges = torch.linspace(0, 1, 5)
    for r in range(2):
        lo = near[r] + (far[r] - near[r]) * edges[:-1]
        hi = near[r] + (far[r] - near[r]) * edges[1:]
        assert ((tj[r] >= lo) & (tj[r] <= hi)).all()
    td = stratified_samples(torch.tensor([1.0]), torch.tensor([100.0]), 2, spacing="disparity")
    # u = 0.25, 0.75: t = 1 / ((1-u)/1 + u/100)
    assert torch.allclose(td[0], torch.tensor([1 / (0.75 + 0.0025), 1 / (0.25 + 0.0075)]))
    tp = stratified_samples(torch.tensor([0.5]), torch.tensor([9.0]), 4, spacing="piecewise")
    # g(0.5) = 0.25, g(9) = 1 - 1/18; s at u = 1/8, 3/8, 5/8, 7/8; t = 2s below 0.5, 1/(2(1-s)) above
    s = 0.25 + (1 - 1 / 18 - 0.25) * torch.tensor([1, 3, 5, 7]) / 8
    expected = torch.where(s < 0.5, 2 * s, 0.5 / (1 - s))
    assert torch.allclose(tp[0], expected) and (tp[0] >= 0.5).all() and (tp[0] <= 9.0).all()
    with pytest.raises(InputError):
        stratified_samples(near, far, 0)
    with pytest.raises(InputError):
        stratified_samples(torch.tensor([0.0]), torch.tensor([1.0]), 3, spacing="disparity")


def test_deltas_edges_merge():
    t = torch.tensor([[1.0, 2.0, 4.0]])
    assert torch.allclose(sample_deltas(t, torch.tensor([5.0])), torch.tensor([[1.0, 2.0, 1.0]]))
    assert torch.allclose(bin_edges(t, torch.tensor([0.5]), torch.tensor([5.0])), torch.tensor([[0.5, 1.5, 3.0, 5.0]]))
    assert torch.equal(
        merge_samples(torch.tensor([[1.0, 3.0]]), torch.tensor([[2.0, 0.5]])), torch.tensor([[0.5, 1.0, 2.0, 3.0]])
    )


def test_invert_cdf_agrees_with_reference():
    rng = np.random.default_rng(1)
    edges = np.sort(rng.uniform(0, 5, size=(64, 17)), axis=1)
    weights = rng.uniform(0, 1, size=(64, 16)) * (rng.uniform(size=(64, 16)) > 0.5)
    u = rng.uniform(0, 1, size=(64, 32))
    fast = invert_cdf(torch.from_numpy(edges), torch.from_numpy(weights), torch.from_numpy(u)).numpy()
    slow = sample_pdf_reference(edges, weights, u)
    assert np.allclose(fast, slow, atol=1e-9)


def test_sample_pdf_follows_the_weights():
    edges = torch.linspace(0, 4, 5)[None].repeat(2, 1)  # bins [0,1] [1,2] [2,3] [3,4]
    weights = torch.tensor([[0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 0.0]])
    t = sample_pdf(edges, weights, 8)
    assert ((t[0] >= 2.0) & (t[0] <= 3.0)).all()  # all mass in bin 2 (padding aside)
    assert torch.allclose(t[1], torch.linspace(0.25, 3.75, 8))  # empty ray: uniform
    g = torch.Generator().manual_seed(0)
    tj = sample_pdf(edges, weights, 8, perturb=True, generator=g)
    assert ((tj[0] >= 2.0) & (tj[0] <= 3.0)).all() and (tj[:, 1:] >= tj[:, :-1]).all()


def test_frame_from_scene_box_and_bounds():
    box = np.array([[-1.0, 0.0, 2.0], [1.0, 4.0, 3.0]])
    c2w = np.tile(np.eye(4), (2, 1, 1))
    frame = make_frame(c2w, scene_box=box)
    assert np.allclose(frame.center, [0.0, 2.0, 2.5]) and frame.scale == 0.5 and frame.contraction == "none"
    assert np.allclose(frame.scene_box_world, box)
    assert np.allclose(frame.points_to_world(frame.points_to_model(box)), box)
    m = frame.world_to_model
    assert np.allclose((m @ np.array([1.0, 4.0, 3.0, 1.0]))[:3], frame.box_max)
    near, far = frame.near_far(torch.tensor([[-3.0, 0.0, 0.0]]), torch.tensor([[1.0, 0.0, 0.0]]))
    assert torch.allclose(near, torch.tensor([2.5])) and torch.allclose(far, torch.tensor([3.5]))
    again = SceneFrame.from_dict(frame.to_dict())
    assert np.allclose(again.world_to_model, frame.world_to_model)


def test_frame_unbounded_and_llff():
    c2w = np.tile(np.eye(4), (3, 1, 1))
    c2w[:, :3, 3] = [[0, 0, 0], [2, 0, 0], [0, 4, 0]]
    frame = make_frame(c2w)
    assert (
        frame.contraction == "linf" and frame.bounds == "planes" and frame.spacing == "piecewise" and frame.scale == 0.5
    )
    llff = make_frame(c2w, near_far=np.array([[1.0, 10.0]] * 3))
    assert llff.bounds == "planes" and np.isclose(llff.far_plane, 1.1) and np.isclose(llff.near_plane, 0.09)
    with pytest.raises(InputError):
        make_frame(np.tile(np.eye(4), (2, 1, 1)))  # all cameras at one point, no box
    with pytest.raises(InputError):
        make_frame(c2w, contraction="sphere")


def test_filter_weights_by_hand():
    w = torch.tensor([[0.0, 0.0, 1.0, 0.0, 0.5]])
    # max pairs: left (w0,w0)..: [0, 0, 1, 1, 0.5]; right: [0, 1, 1, 0.5, 0.5]
    assert torch.allclose(filter_weights(w), torch.tensor([[0.0, 0.5, 1.0, 0.75, 0.5]]))
