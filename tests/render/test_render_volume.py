"""Compositing (Eqs. 7–10): transmittance, weights, colour, depth, worked out by hand."""

import math

import pytest
import torch
from engine_fixtures import one_thread  # noqa: F401 (autouse fixture)

from nerftwin.errors import InputError
from nerftwin.render.volume import (
    alphas,
    background_colours,
    composite,
    compositing_weights,
    expected_depth,
    median_depth,
    transmittance,
    volume_render,
)


def test_transmittance_and_weights_by_hand():
    sigma = torch.tensor([[1.0, 2.0, 0.0]], dtype=torch.float64)
    deltas = torch.tensor([[0.5, 0.5, 1.0]], dtype=torch.float64)
    # optical depths 0.5, 1.0, 0 → T = 1, e^-0.5, e^-1.5 ; α = 1-e^-0.5, 1-e^-1, 0
    t_expected = [1.0, math.exp(-0.5), math.exp(-1.5)]
    a_expected = [1 - math.exp(-0.5), 1 - math.exp(-1.0), 0.0]
    w_expected = [1 - math.exp(-0.5), math.exp(-0.5) - math.exp(-1.5), 0.0]
    assert torch.allclose(transmittance(sigma, deltas)[0], torch.tensor(t_expected, dtype=torch.float64))
    assert torch.allclose(alphas(sigma, deltas)[0], torch.tensor(a_expected, dtype=torch.float64))
    w = compositing_weights(sigma, deltas)
    assert torch.allclose(w[0], torch.tensor(w_expected, dtype=torch.float64))
    # telescoping: Σ w = 1 - exp(-Σ σ δ)
    assert math.isclose(float(w.sum()), 1 - math.exp(-1.5), rel_tol=1e-12)


def test_volume_render_colour_and_depth_by_hand():
    # two samples at t = 1 and 3 with weights 0.5 and 0.25 (α1 = 0.5, α2 = 0.5)
    sigma = torch.tensor([[math.log(2.0), math.log(2.0)]], dtype=torch.float64)
    deltas = torch.ones(1, 2, dtype=torch.float64)
    t = torch.tensor([[1.0, 3.0]], dtype=torch.float64)
    rgb = torch.tensor([[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]], dtype=torch.float64)
    bg = torch.tensor([[0.0, 0.0, 1.0]], dtype=torch.float64)
    near, far = torch.tensor([0.5], dtype=torch.float64), torch.tensor([4.0], dtype=torch.float64)
    out = volume_render(rgb, sigma, t, deltas, near, far, bg)
    assert torch.allclose(out["weights"][0], torch.tensor([0.5, 0.25], dtype=torch.float64))
    assert torch.allclose(out["rgb"][0], torch.tensor([0.5, 0.25, 0.25], dtype=torch.float64))
    assert math.isclose(float(out["accumulation"][0]), 0.75)
    assert math.isclose(float(out["depth"][0]), (0.5 * 1 + 0.25 * 3) / 0.75)  # 5/3
    assert math.isclose(float(out["depth_median"][0]), 1.0)  # cumulative weight reaches 0.5 at t = 1
    # of the weight that terminates (0.75), 2/3 lies at t = 1: the quartiles are t = 1 and t = 3
    assert math.isclose(float(out["depth_spread"][0]), 2.0)


def test_empty_and_opaque_rays():
    t = torch.tensor([[1.0, 2.0, 3.0], [1.0, 2.0, 3.0]])
    sigma = torch.tensor([[0.0, 0.0, 0.0], [0.0, 1e4, 0.0]])
    deltas = torch.ones(2, 3)
    near, far = torch.tensor([0.5, 0.5]), torch.tensor([3.5, 3.5])
    rgb = torch.full((2, 3, 3), 0.2)
    out = volume_render(rgb, sigma, t, deltas, near, far, torch.ones(2, 3))
    assert torch.allclose(out["rgb"][0], torch.ones(3)) and float(out["accumulation"][0]) == 0.0
    assert float(out["depth"][0]) == 3.5 and float(out["depth_median"][0]) == 3.5  # empty ray: far
    assert torch.allclose(out["rgb"][1], torch.full((3,), 0.2)) and math.isclose(
        float(out["depth"][1]), 2.0, rel_tol=1e-5
    )
    assert float(out["depth_spread"][1]) == 0.0  # all its weight in one sample


def test_depth_helpers_clip_and_median():
    w = torch.tensor([[0.1, 0.3, 0.2]])
    t = torch.tensor([[1.0, 2.0, 3.0]])
    assert math.isclose(
        float(expected_depth(w, t, torch.tensor([0.0]), torch.tensor([10.0]))), (0.1 + 0.6 + 0.6) / 0.6, rel_tol=1e-6
    )
    assert float(expected_depth(w, t, torch.tensor([2.5]), torch.tensor([10.0]))) == 2.5  # clipped to near
    assert float(median_depth(w, t, torch.tensor([9.0]))) == 3.0  # 0.1, 0.4, 0.6: reaches 0.5 at t = 3
    assert float(median_depth(w * 0.5, t, torch.tensor([9.0]))) == 9.0  # never reaches 0.5


def test_composite_gradient_flows_to_density_and_colour():
    sigma = torch.tensor([[0.5, 1.0]], requires_grad=True)
    rgb = torch.rand(1, 2, 3, requires_grad=True)
    w = compositing_weights(sigma, torch.ones(1, 2))
    composite(w, rgb).sum().backward()
    assert sigma.grad is not None and rgb.grad is not None and torch.isfinite(sigma.grad).all()


def test_background_colours():
    assert torch.equal(background_colours("white", 2), torch.ones(2, 3))
    assert torch.equal(background_colours("black", 2), torch.zeros(2, 3))
    a = background_colours("random", 4, generator=torch.Generator().manual_seed(3))
    b = background_colours("random", 4, generator=torch.Generator().manual_seed(3))
    assert torch.equal(a, b) and a.shape == (4, 3) and (a >= 0).all() and (a <= 1).all()
    learned = torch.tensor([0.1, 0.2, 0.3], requires_grad=True)
    out = background_colours("learned", 5, learned=learned)
    out.sum().backward()
    assert out.shape == (5, 3) and torch.allclose(learned.grad, torch.full((3,), 5.0))
    with pytest.raises(InputError):
        background_colours("learned", 2)
    with pytest.raises(InputError):
        background_colours("green", 2)
