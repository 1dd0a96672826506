"""The C grid kernel (``render.grid_march``) against the fast field's PyTorch rendering path, its reference."""

import ctypes

import pytest
import torch

from nerftwin.field.fast import FastConfig, FastModel
from nerftwin.render import grid_march, native

pytestmark = pytest.mark.skipif(not grid_march.available(), reason="no C compiler: the kernel cannot be built")


def _blobs_model(sh_degree: int, seed: int, haze: float) -> FastModel:
    """A 40³ grid over [−1, 1]³ with a few dense blobs in a haze, random colours, and its occupancy."""
    config = FastConfig(resolution_start=40, resolution=40, upsample_steps=(), sh_degree=sh_degree)
    model = FastModel(config, "none")
    grid = model.grid
    generator = torch.Generator().manual_seed(seed)
    points = grid.grid_points()
    raw = torch.full((len(points),), -8.0)
    for _ in range(4):
        centre = torch.rand(3, generator=generator) * 1.4 - 0.7
        radius = 0.1 + 0.25 * float(torch.rand(1, generator=generator))
        inside = ((points - centre) ** 2).sum(dim=1) < radius**2
        raw[inside] = 6.0 + 3.0 * torch.rand(int(inside.sum()), generator=generator)
    raw += haze * torch.randn(len(points), generator=generator)
    with torch.no_grad():
        grid.density_grid[:, 0] = raw
        grid.colour_grid.normal_(0, 1, generator=generator)
    grid.update_occupancy()
    model.eval()
    return model


def _rays(n: int, seed: int, low: float | list = -0.8, high: float | list = 0.8) -> tuple[torch.Tensor, ...]:
    """Rays from a sphere of radius 3 towards points between ``low`` and ``high`` (each a number or (3,)): origins,
    unit directions, near, far, background."""
    generator = torch.Generator().manual_seed(seed)
    origins = torch.nn.functional.normalize(torch.randn(n, 3, generator=generator), dim=1) * 3.0
    low, high = torch.as_tensor(low), torch.as_tensor(high)
    targets = low + torch.rand(n, 3, generator=generator) * (high - low)
    directions = torch.nn.functional.normalize(targets - origins, dim=1)
    near, far = torch.full((n,), 0.5), torch.full((n,), 6.0)
    return origins, directions, near, far, torch.rand(n, 3, generator=generator)


def _render(model: FastModel, rays: tuple[torch.Tensor, ...], native_on: bool, monkeypatch) -> dict:
    monkeypatch.setenv(native.NATIVE_ENV, "1" if native_on else "0")
    with torch.no_grad():
        assert model._native_rendering(rays[0]) == native_on
        return model.render_rays(*rays)


@pytest.mark.parametrize("sh_degree, seed, haze", [(0, 0, 0.0), (1, 1, 1.5), (2, 2, 3.0)])
def test_the_kernel_renders_what_the_pytorch_path_renders(sh_degree, seed, haze, monkeypatch):
    model = _blobs_model(sh_degree, seed, haze)
    rays = _rays(3000, seed)
    kernel = _render(model, rays, True, monkeypatch)
    reference = _render(model, rays, False, monkeypatch)
    assert float(reference["accumulation"].max()) > 0.99  # rays that stop in a blob
    assert float(reference["accumulation"].min()) < 0.01  # and rays that miss them all
    # the same samples, kept and composited (the march strides over empty blocks, and stops at the termination)
    assert abs(float(kernel["n_samples"]) - float(reference["n_samples"])) <= 1e-4 * float(reference["n_samples"])
    for key, tolerance in (("rgb", 2e-5), ("accumulation", 2e-5), ("depth_median", 1e-4)):
        torch.testing.assert_close(kernel[key], reference[key], rtol=0.0, atol=tolerance, msg=key)
    # the expected depth divides by the accumulation: rounding grows where there is little of it
    seen = reference["accumulation"] > 0.01
    torch.testing.assert_close(kernel["depth"][seen], reference["depth"][seen], rtol=0.0, atol=1e-4)
    torch.testing.assert_close(kernel["depth"], reference["depth"], rtol=0.0, atol=1e-2)
    # a quartile moves by a sample where the accumulated weight meets it within float rounding
    spread = (kernel["depth_spread"] - reference["depth_spread"]).abs()
    assert float((spread > 1e-4).float().mean()) < 0.005
    assert float(spread.max()) <= 2 * model.grid.step_size + 1e-5


def test_empty_blocks_are_crossed_in_strides_and_lose_no_sample(monkeypatch):
    # one small blob: most of each ray's samples lie in empty blocks
    model = _blobs_model(1, 3, 0.0)
    occupancy = torch.zeros_like(model.grid.occupancy)
    occupancy[16:24, 8:12, 24:28] = True
    model.grid.occupancy = occupancy
    blocks = grid_march.block_occupancy(occupancy)
    assert blocks.shape == (10, 10, 10)
    assert int(blocks.sum()) == 2  # x 16–19 and 20–23, y 8–11, z 24–27
    lower = -1.0 + 2.0 * torch.tensor([16.0, 8.0, 24.0]) / 39  # the occupied points' box
    upper = -1.0 + 2.0 * torch.tensor([23.0, 11.0, 27.0]) / 39
    rays = _rays(4000, 4, lower, upper)
    kernel = _render(model, rays, True, monkeypatch)
    reference = _render(model, rays, False, monkeypatch)
    assert float(reference["n_samples"]) > 1000
    assert float(kernel["n_samples"]) == float(reference["n_samples"])
    torch.testing.assert_close(kernel["rgb"], reference["rgb"], rtol=0.0, atol=2e-5)


def test_a_training_step_marches_the_samples_the_pytorch_path_keeps(monkeypatch):
    model = _blobs_model(1, 5, 1.5)
    model.train()
    origins, directions, near, far, background = _rays(2000, 5)
    jitter = torch.rand(2000, generator=torch.Generator().manual_seed(9))
    ray, t = grid_march.march_grid_rays(model._grid_arrays(), origins, directions, near, far, jitter)
    # the reference: the PyTorch march with the same jitter, then its pass 1
    monkeypatch.setattr(model, "_jitter", lambda *args: jitter)
    with torch.no_grad():
        marched = model._march(origins, directions, near, far, True, None)
        want_ray, want_t, _, _, _ = model._pass_one(*marched, 2000)
    assert len(want_ray) > 20000
    assert torch.equal(ray, want_ray)
    torch.testing.assert_close(t, want_t, rtol=0.0, atol=1e-6)
    # and the step itself: the same outputs and gradients either way
    grads = {}
    for flag in ("1", "0"):
        monkeypatch.setenv(native.NATIVE_ENV, flag)
        model.zero_grad(set_to_none=True)
        assert model._native_march(origins) == (flag == "1")
        out = model.render_rays(origins, directions, near, far, background, perturb=True)
        (out["rgb"].sum() + out["depth"].sum()).backward()
        grads[flag] = (
            out["rgb"].detach(),
            model.grid.density_grid.grad.to_dense(),
            model.grid.colour_grid.grad.to_dense(),
        )
    for kernel, reference in zip(grads["1"], grads["0"]):
        torch.testing.assert_close(kernel, reference, rtol=1e-5, atol=1e-5)


def test_block_occupancy_is_any_over_each_block():
    generator = torch.Generator().manual_seed(0)
    occupancy = torch.rand(9, 5, 7, generator=generator) > 0.97
    blocks = grid_march.block_occupancy(occupancy, block=4)
    assert blocks.shape == (3, 2, 2)
    for index in torch.cartesian_prod(torch.arange(3), torch.arange(2), torch.arange(2)):
        x, y, z = (int(v) * 4 for v in index)
        assert bool(blocks[tuple(index)]) == bool(occupancy[x : x + 4, y : y + 4, z : z + 4].any())


def test_a_missing_compiler_falls_back_with_a_reason(tmp_path, monkeypatch):
    monkeypatch.setattr(native, "_loaded", {})
    monkeypatch.setenv("NERFTWIN_CACHE", str(tmp_path))
    monkeypatch.setattr(native, "compiler", lambda: None)
    assert native.load(grid_march.KERNEL) is None
    assert "no C compiler" in native.unavailable_reason(grid_march.KERNEL)
    assert not grid_march.available()
    with pytest.raises(RuntimeError, match="not available"):
        grid_march.render_grid_rays(None, *_rays(2, 0))  # type: ignore[arg-type]


def test_the_library_is_built_once_into_the_cache(tmp_path, monkeypatch):
    monkeypatch.setattr(native, "_loaded", {})
    monkeypatch.setenv("NERFTWIN_CACHE", str(tmp_path))
    library = native.load(grid_march.KERNEL)
    assert isinstance(library, ctypes.CDLL)
    path = native.library_path(grid_march.KERNEL)
    assert path.parent == tmp_path / "native"
    assert path.exists()
    assert [p.name for p in path.parent.iterdir()] == [path.name]  # no temporary file left
    built = path.stat().st_mtime_ns
    monkeypatch.setattr(native, "_loaded", {})
    assert native.load(grid_march.KERNEL) is not None
    assert path.stat().st_mtime_ns == built
    monkeypatch.setenv(native.NATIVE_ENV, "0")
    assert native.load(grid_march.KERNEL) is None
    assert "NERFTWIN_NATIVE=0" in native.unavailable_reason(grid_march.KERNEL)
