"""The fast model's training-time pieces: total variation merged into the look-up, sparsity, two-level march, median
depth, pruning."""

import math

import pytest
import torch

from nerftwin.field.fast import FastConfig, FastModel
from nerftwin.field.sparse_grid import gather_trilinear_reference


def _model(**kw) -> FastModel:
    torch.manual_seed(0)
    model = FastModel(FastConfig(resolution_start=12, resolution=12, upsample_steps=(), **kw), "none")
    with torch.no_grad():
        model.grid.density_grid.normal_(0, 1)
        model.grid.colour_grid.normal_(0, 1)
    model.train()
    return model


def _rays(n: int = 32) -> tuple[torch.Tensor, ...]:
    torch.manual_seed(1)
    origins = torch.tensor([[0.0, 0.0, 3.0]]).repeat(n, 1)
    directions = torch.nn.functional.normalize(torch.randn(n, 3) * 0.15 + torch.tensor([0.0, 0.0, -1.0]), dim=1)
    return origins, directions, torch.full((n,), 1.0), torch.full((n,), 5.0), torch.ones(n, 3)


def test_merged_total_variation_equals_the_separate_one_and_its_gradient():
    model = _model(tv_density=1.0, sparsity=0.0, termination=0.0)
    origins, directions, near, far, background = _rays()
    out = model.render_rays(
        origins, directions, near, far, background, perturb=True, generator=torch.Generator().manual_seed(5)
    )
    out["loss_tv"].backward()
    merged_grad = model.grid.density_grid.grad.to_dense()
    # reference: replay the march's draws, then the same pairs through the dense, plain-indexing look-up
    replay = torch.Generator().manual_seed(5)
    model._march(origins, directions, near, far, True, replay)
    pairs, signs = model.grid.tv_pairs(replay)
    table = model.grid.density_grid.detach().clone().requires_grad_(True)
    ref = (gather_trilinear_reference(table, pairs, signs)[:, 0] ** 2).mean() * 3.0
    ref.backward()
    torch.testing.assert_close(out["loss_tv"].detach(), ref.detach())
    torch.testing.assert_close(merged_grad, table.grad)
    # and by hand: pair (a, b) contributes (g[b] − g[a])²
    g = model.grid.density_grid.detach()[:, 0]
    torch.testing.assert_close(ref.detach(), ((g[pairs[:, 1]] - g[pairs[:, 0]]) ** 2).mean() * 3.0)


def test_sparsity_per_ray_is_the_per_sample_mean_times_samples_per_ray():
    origins, directions, near, far, background = _rays()
    per_sample = _model(sparsity=1e-3, tv_density=0.0)
    per_ray = _model(sparsity=1e-3, tv_density=0.0, sparsity_mean="ray")
    a = per_sample.render_rays(origins, directions, near, far, background)
    b = per_ray.render_rays(origins, directions, near, far, background)
    samples = float(a["n_samples"])
    assert samples > 2 * len(origins)  # several samples per ray, so the two differ
    torch.testing.assert_close(b["loss_sparsity"], a["loss_sparsity"] * samples / len(origins))


def test_two_level_march_gives_exactly_the_samples_of_the_plain_march():
    torch.manual_seed(2)
    model = _model()
    grid = model.grid
    for trial in range(3):
        occ = torch.zeros(tuple(grid.shape.tolist()), dtype=torch.bool)
        blobs = torch.randint(0, int(grid.shape.min()), (4 + trial, 3))
        occ[blobs[:, 0], blobs[:, 1], blobs[:, 2]] = True  # a few isolated grid points: the hardest case
        grid.occupancy = occ
        origins = torch.randn(300, 3) * 0.3 + torch.tensor([0.0, 0.0, 3.0])
        directions = torch.nn.functional.normalize(torch.randn(300, 3) * 0.4 + torch.tensor([0.0, 0.0, -1.0]), dim=1)
        near, far = torch.full((300,), 0.5), torch.full((300,), 6.0)
        assert model._segment_occupancy() is not None  # the occupancy is sparse: the two-level path runs
        fast = model._march(origins, directions, near, far, True, torch.Generator().manual_seed(trial), skip=True)
        plain = model._march(origins, directions, near, far, True, torch.Generator().manual_seed(trial), skip=False)
        assert len(plain[0]) > 0
        for a, b in zip(fast, plain):
            assert torch.equal(a, b)


def test_median_depth_is_exact_inside_a_sample_for_a_uniform_medium():
    model = _model(termination=0.0)
    model.eval()
    sigma = 0.6931471805599453 / 0.3  # the weight reaches 0.5 at ln 2 / σ = 0.3 past the entry
    with torch.no_grad():
        model.grid.density_grid.fill_(model.grid.raw_for(sigma))
    assert float(model.grid.sigma(model.grid.density_grid.detach()[:1, 0])) == pytest.approx(sigma, rel=1e-5)
    origins = torch.tensor([[0.0, 0.0, 3.0], [0.3, -0.2, 3.0]])
    directions = torch.tensor([[0.0, 0.0, -1.0], [0.0, 0.0, -1.0]])
    out = model.render_rays(origins, directions, torch.zeros(2), torch.full((2,), 6.0), torch.ones(2, 3))
    # entry into the box at t = 2; a sample-centre answer would be off by up to half a step (0.045)
    torch.testing.assert_close(out["depth_median"], torch.full((2,), 2.3), atol=1e-4, rtol=0)
    # the quartiles of the termination distance: an exponential from the entry (t = 2) cut at the exit
    # (t = 4), x_q = −ln(1 − q (1 − e^(−2σ))) / σ past the entry; depth_spread takes the first sample
    # past each quartile, so it is exact to within one step (0.09)
    quartile = lambda q: -math.log(1.0 - q * (1.0 - math.exp(-2.0 * sigma))) / sigma  # noqa: E731
    expected = quartile(0.75) - quartile(0.25)
    assert torch.all((out["depth_spread"] - expected).abs() <= 0.091), (out["depth_spread"], expected)


def test_occupancy_waits_for_its_start_and_clears_what_it_leaves_out():
    model = _model(occupancy_start=20, occupancy_every=4, occupancy_alpha=0.05, clear_empty=True, keep_faces=False)
    grid = model.grid
    with torch.no_grad():
        grid.density_grid.fill_(-20.0)  # empty everywhere …
        sy, sz = int(grid.shape[1]), int(grid.shape[2])
        grid.density_grid[(5 * sy + 5) * sz + 5] = 100.0  # … but one opaque grid point, inside
    model.before_step(8)
    assert bool(grid.occupancy.all())  # before occupancy_start nothing is pruned
    model.before_step(20)
    occ = grid.occupancy.reshape(-1)
    assert int(occ.sum()) == 27  # the opaque point and its 26 neighbours
    sigma = grid.sigma(grid.density_grid.detach()[:, 0])
    alpha = 1.0 - torch.exp(-sigma * grid.step_size)
    assert float(alpha[~occ].max()) <= 0.1 * 0.05 + 1e-6  # left-out points hold at most a tenth of the threshold
    assert float(alpha.max()) > 0.99  # the opaque point is untouched


def test_keep_faces_never_prunes_the_box_faces():
    model = _model(occupancy_start=0, occupancy_alpha=0.05, keep_faces=True)
    grid = model.grid
    with torch.no_grad():
        grid.density_grid.fill_(-20.0)  # empty everywhere
    grid.update_occupancy()
    occ = grid.occupancy
    n = int(grid.shape[0])
    inner = torch.zeros_like(occ)
    inner[2:-2, 2:-2, 2:-2] = True  # two layers in: the faces, dilated by one point, stop short of it
    assert bool(occ[0].all() and occ[-1].all() and occ[:, 0].all() and occ[:, :, -1].all() and occ[1].all())
    assert not bool(occ[inner].any())
    assert int(occ.sum()) == n**3 - (n - 4) ** 3
