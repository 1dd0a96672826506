"""The fast grid model against slow, obvious references."""

import math

import numpy as np
import pytest
import torch

from nerftwin.errors import InputError
from nerftwin.field.fast import FastConfig, FastModel, sh_basis
from nerftwin.field.sparse_grid import (
    KERNEL,
    LazyAdam,
    _weighted_rows_native,
    _weighted_rows_torch,
    gather_trilinear,
    gather_trilinear_reference,
    trilinear_lookup,
    trilinear_lookup_reference,
)
from nerftwin.render import native
from nerftwin.render.volume import volume_render


def test_gather_matches_the_dense_reference():
    torch.manual_seed(0)
    table = torch.randn(500, 4, requires_grad=True)
    ref_table = table.detach().clone().requires_grad_(True)
    index, weights = torch.randint(0, 500, (200, 8)), torch.rand(200, 8)
    upstream = torch.randn(200, 4)
    out = gather_trilinear(table, index, weights)
    ref = gather_trilinear_reference(ref_table, index, weights)
    torch.testing.assert_close(out, ref)
    (out * upstream).sum().backward()
    (ref * upstream).sum().backward()
    assert table.grad.is_sparse
    torch.testing.assert_close(table.grad.to_dense(), ref_table.grad)


@pytest.mark.skipif(native.load(KERNEL) is None, reason="no C compiler: the gather kernel cannot be built")
def test_gather_kernel_equals_index_select_and_bmm():
    generator = torch.Generator().manual_seed(2)
    table = torch.randn(3000, 12, generator=generator)
    for corners in (8, 2):  # trilinear corners; the total variation's pairs
        index = torch.randint(0, 3000, (20000, corners), generator=generator)
        weights = torch.randn(20000, corners, generator=generator)
        kernel = _weighted_rows_native(table, index, weights)
        assert kernel is not None
        torch.testing.assert_close(kernel, _weighted_rows_torch(table, index, weights), rtol=1e-5, atol=1e-5)
    with pytest.raises(IndexError):
        _weighted_rows_native(table, torch.tensor([[0, 3000]]), torch.ones(1, 2))
    # a gradient to carry through the weights: the kernel declines, and PyTorch's gather carries it
    weights = torch.rand(5, 8, requires_grad=True)
    assert _weighted_rows_native(table, torch.randint(0, 3000, (5, 8)), weights) is None
    gather_trilinear(table, torch.randint(0, 3000, (5, 8)), weights).sum().backward()
    assert weights.grad is not None


def test_trilinear_lookup_equals_the_per_corner_reference():
    shape = (5, 7, 3)
    generator = torch.Generator().manual_seed(1)
    inside = torch.rand(1000, 3, generator=generator) * (torch.tensor(shape) - 1)
    edges = torch.tensor([[0.0, 0.0, 0.0], [4.0, 6.0, 2.0], [-1.0, 3.5, 9.0], [4.0, 0.5, 2.0]])  # corners, outside
    u = torch.cat([inside, edges])
    index, weights = trilinear_lookup(u, shape)
    want_index, want_weights = trilinear_lookup_reference(u, shape)
    assert torch.equal(index, want_index) and torch.equal(weights, want_weights)
    assert index.min() >= 0 and index.max() < 5 * 7 * 3 and torch.allclose(weights.sum(dim=1), torch.ones(len(u)))
    # the grid point (4, 6, 2) is the last flat index and takes all the weight
    assert int(index[1000][weights[1000].argmax()]) == 0 and int(index[1001][weights[1001].argmax()]) == 5 * 7 * 3 - 1


def test_lazy_adam_equals_adam_on_touched_rows_and_leaves_the_rest():
    torch.manual_seed(0)
    a = torch.randn(40, 3, requires_grad=True)
    b = a.detach().clone().requires_grad_(True)
    lazy, adam = LazyAdam([a], lr=0.05), torch.optim.Adam([b], lr=0.05, betas=(0.9, 0.99), eps=1e-15)
    every_row = torch.arange(40)[:, None].repeat(1, 8)
    for _ in range(4):
        w, g = torch.rand(40, 8), torch.randn(40, 3)
        for opt, p, fn in ((lazy, a, gather_trilinear), (adam, b, gather_trilinear_reference)):
            opt.zero_grad()
            (fn(p, every_row, w) * g).sum().backward()
            opt.step()
    torch.testing.assert_close(a, b)
    before = a.detach().clone()
    lazy.zero_grad()
    (gather_trilinear(a, torch.tensor([[3] * 8]), torch.ones(1, 8)) * torch.ones(1, 3)).sum().backward()
    lazy.step()
    changed = (a.detach() != before).any(dim=1)
    assert changed.tolist() == [i == 3 for i in range(40)]


@pytest.mark.skipif(native.load(KERNEL) is None, reason="no C compiler: the LazyAdam kernel cannot be built")
def test_lazy_adam_kernel_equals_the_pytorch_step(monkeypatch):
    # sparse gradients with repeated rows on part of a (5000, 12) table, three steps, each way
    generator = torch.Generator().manual_seed(3)
    start = torch.randn(5000, 12, generator=generator)
    steps = []
    for _ in range(3):
        rows = torch.randint(0, 2000, (2500, 8), generator=generator)
        steps.append((rows, torch.rand(2500, 8, generator=generator), torch.randn(2500, 12, generator=generator)))
    results = {}
    for flag in ("1", "0"):
        monkeypatch.setenv(native.NATIVE_ENV, flag)
        table = start.clone().requires_grad_(True)
        optimizer = LazyAdam([table], lr=0.05)
        for rows, weights, upstream in steps:
            optimizer.zero_grad()
            (gather_trilinear(table, rows, weights) * upstream).sum().backward()
            optimizer.step()
        state = optimizer.state[table]
        results[flag] = (table.detach(), state["exp_avg"], state["exp_avg_sq"])
        if flag == "1":
            assert "touched" in state
            assert int(state["touched"].sum()) == 0  # left clear for the next step
            assert float(state["scratch"].abs().sum()) == 0.0
            assert "touched" not in optimizer.state_dict()["state"][0]
    for kernel, reference in zip(results["1"], results["0"]):
        torch.testing.assert_close(kernel, reference, rtol=1e-5, atol=1e-6)
    assert torch.equal(results["1"][0][2000:], start[2000:])  # rows never touched never move


def test_sh_basis_values():
    d = torch.tensor([[0.0, 0.0, 1.0]])
    np.testing.assert_allclose(sh_basis(d, 1)[0].numpy(), [0.28209479, 0.0, 0.48860251, 0.0], rtol=1e-6)
    assert sh_basis(d, 2).shape == (1, 9)


def _model(**kw) -> FastModel:
    config = FastConfig(resolution_start=12, resolution=12, upsample_steps=(), **kw)
    return FastModel(config, "none")


def test_interpolation_is_exact_on_a_linear_grid():
    model = _model()
    grid = model.grid
    axes = [torch.linspace(-1, 1, int(n)) for n in grid.shape]
    x, y, z = torch.meshgrid(*axes, indexing="ij")
    with torch.no_grad():
        grid.density_grid[:, 0] = (0.3 * x + 0.2 * y - 0.5 * z).reshape(-1)
    points = torch.rand(100, 3) * 2 - 1
    # σ = softplus(raw + shift) / final grid spacing (voxel units: 11 spacings over the box's side of 2)
    expected = (
        torch.nn.functional.softplus(0.3 * points[:, 0] + 0.2 * points[:, 1] - 0.5 * points[:, 2] + grid._shift())
        * 11
        / 2.0
    )
    torch.testing.assert_close(grid.density(points), expected, rtol=1e-5, atol=1e-5)
    frame_units = _model(density_per_voxel=False).grid
    assert frame_units._unit() == 1.0


def test_sampled_density_equals_the_corner_gather():
    # the no-gradient look-up (one grid_sample) against the per-corner reference, on an uneven box and grid,
    # inside the box and beyond every face (clamped to the border alike), and with contraction
    torch.manual_seed(3)
    for contraction in ("none", "linf"):
        model = FastModel(FastConfig(resolution_start=9, resolution=9, upsample_steps=()), contraction)
        grid = model.grid
        if contraction == "none":
            grid.set_box(torch.tensor([-0.5, -1.0, -0.25]), torch.tensor([0.5, 1.0, 0.25]))
        with torch.no_grad():
            grid.density_grid.normal_(0, 3)
        points = torch.cat([torch.rand(500, 3) * 2 - 1, torch.randn(100, 3) * 4])
        g = grid.to_grid(points)
        u = (g - grid.box_min) / (grid.box_max - grid.box_min) * (grid.shape - 1)
        index, weights = trilinear_lookup_reference(u, tuple(int(n) for n in grid.shape))
        want = gather_trilinear_reference(grid.density_grid.detach(), index, weights)[:, 0]
        torch.testing.assert_close(grid.raw_density_sampled(g), want, rtol=1e-5, atol=1e-5)
        with torch.no_grad():
            torch.testing.assert_close(grid.density(points), grid.sigma(want), rtol=1e-5, atol=1e-4)


def test_packed_rendering_equals_dense_compositing():
    # every output, on the gradient path (training) and the no-gradient one (export, evaluation)
    torch.manual_seed(0)
    model = _model(termination=0.0, init_alpha=0.05)
    with torch.no_grad():
        model.grid.density_grid.normal_(0, 2)
        model.grid.colour_grid.normal_(0, 1)
    origins = torch.tensor([[0.0, 0.0, 3.0], [0.2, -0.1, 3.0], [3.0, 3.0, 3.0], [-0.3, 0.4, 3.0]])
    directions = torch.nn.functional.normalize(
        torch.tensor([[0.0, 0.0, -1.0], [0.1, 0.05, -1.0], [1.0, 0.0, 0.0], [0.05, -0.1, -1.0]]), dim=1
    )
    near, far = torch.full((4,), 0.0), torch.full((4,), 6.0)
    background = torch.tensor([[1.0, 1.0, 1.0]] * 4)
    model.eval()
    with torch.enable_grad():
        slow = model.render_rays(origins, directions, near, far, background)
    with torch.no_grad():
        fast = model.render_rays(origins, directions, near, far, background)
    # reference: the same evenly spaced samples through the box, composited densely (R, S)
    step = model.grid.step_size
    keys = ("rgb", "accumulation", "depth", "depth_median", "depth_spread")
    refs = {key: [] for key in keys}
    for r in range(4):
        inv = 1.0 / torch.where(directions[r].abs() < 1e-12, torch.full((3,), 1e-12), directions[r])
        t0, t1 = (-1 - origins[r]) * inv, (1 - origins[r]) * inv
        lo, hi = max(0.0, float(torch.minimum(t0, t1).max())), min(6.0, float(torch.maximum(t0, t1).min()))
        n = max(0, math.ceil((hi - lo) / step - 0.5))
        if n == 0:
            for key, value in zip(keys, (background[r], 0.0, far[r], far[r], 0.0)):
                refs[key].append(torch.as_tensor(value))
            continue
        t = lo + (torch.arange(n, dtype=torch.float32) + 0.5) * step
        pts = origins[r] + directions[r] * t[:, None]
        with torch.no_grad():
            rgb, sigma = model.grid(pts, directions[r].expand(n, 3))
        ref = volume_render(
            rgb[None], sigma[None], t[None], torch.full((1, n), step), near[:1], far[:1], background[:1]
        )
        for key in keys:
            refs[key].append(ref[key][0])
    ref = {key: torch.stack(value).float() for key, value in refs.items()}
    for out in (slow, fast):
        torch.testing.assert_close(out["accumulation"], ref["accumulation"], rtol=1e-4, atol=1e-5)
        torch.testing.assert_close(out["depth"], ref["depth"], rtol=1e-4, atol=1e-4)
        torch.testing.assert_close(out["depth_spread"], ref["depth_spread"], rtol=1e-4, atol=1e-4)
        # the fast model places the median inside the crossing sample; volume returns the sample's t
        assert ((out["depth_median"] - ref["depth_median"]).abs() <= 0.5 * step + 1e-5).all()
    torch.testing.assert_close(slow["rgb"], ref["rgb"], rtol=1e-4, atol=1e-5)
    n_samples = float(fast["n_samples"])
    torch.testing.assert_close(fast["rgb"], ref["rgb"], rtol=0.0, atol=1e-5 + 1e-4 * n_samples)  # COLOUR_MIN_WEIGHT
    acc = slow["accumulation"].detach()
    assert acc[2] == 0 and 0.05 < float(acc[0]) < 1.0  # a miss; a partial hit


def test_upsampling_keeps_the_field_and_checkpoints_reload():
    torch.manual_seed(0)
    config = FastConfig(resolution_start=10, resolution=19, upsample_steps=(5,))
    model = FastModel(config, "none")
    with torch.no_grad():
        model.grid.density_grid.normal_(0, 1)
    points = torch.rand(200, 3) * 1.6 - 0.8
    before = model.grid.density(points)
    assert model.before_step(5) is True
    assert model.grid.shape.max() == 19
    after = model.grid.density(points)
    assert (after - before).abs().median() < 0.15 * before.abs().median()
    fresh = FastModel(config, "none")
    fresh.load_state_dict(model.state_dict())
    torch.testing.assert_close(fresh.grid.density(points), after)


def test_a_skipped_growth_keeps_the_grid_and_the_next_goes_to_its_own_resolution():
    config = FastConfig(resolution_start=10, resolution=40, upsample_steps=(5, 9))  # schedule 10 → 20 → 40
    model = FastModel(config, "none")
    assert model.growth_at(4) == 1.0 and model.growth_at(5) == pytest.approx(2.0)
    assert model.before_step(5, grow=False) is False
    assert int(model.grid.shape.max()) == 10
    assert model.growth_at(9) == pytest.approx(4.0)  # from 10 straight to 40
    assert model.before_step(9) is True and int(model.grid.shape.max()) == 40


def test_config_errors():
    with pytest.raises(InputError):
        FastConfig(resolution_start=200, resolution=100)
    with pytest.raises(InputError):
        FastConfig(sh_degree=3)


def test_distortion_loss_starts_at_its_step():
    """``distortion_start``: no distortion term before that training step, the packed loss from it on."""
    model = _model(distortion=0.01, distortion_start=10, termination=0.0)
    model.train()
    origins = torch.tensor([[0.0, 0.0, 3.0], [0.2, -0.1, 3.0]])
    directions = torch.nn.functional.normalize(torch.tensor([[0.0, 0.0, -1.0], [0.1, 0.05, -1.0]]), dim=1)
    near, far, background = torch.zeros(2), torch.full((2,), 6.0), torch.ones(2, 3)
    model.before_step(5)
    assert "loss_distortion" not in model.render_rays(origins, directions, near, far, background)
    model.before_step(10)
    out = model.render_rays(origins, directions, near, far, background)
    assert float(out["loss_distortion"].detach()) > 0.0
