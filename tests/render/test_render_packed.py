"""Packed compositing (nerftwin.render.packed) against the dense reference (nerftwin.render.volume).

Rays of random densities, colours and sample spacings are composited twice: padded into (R, S)
tensors for ``volume`` (padding samples have σ = 0, so they weigh nothing) and packed into (M,)
tensors, several samples or none per ray. Every output must agree, values and gradients.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from nerftwin.render import packed, volume


def _rays(seed: int, n_rays: int, max_samples: int, empty: bool = True) -> dict:
    """Random rays; per ray 0..max_samples samples (at least 1 when ``empty`` is False)."""
    g = torch.Generator().manual_seed(seed)
    counts = torch.randint(0 if empty else 1, max_samples + 1, (n_rays,), generator=g)
    if not empty:
        counts[0] = max_samples
    s = max(int(counts.max()), 1)
    delta = 0.01 + 0.2 * torch.rand(n_rays, s, generator=g, dtype=torch.float64)
    t = 1.0 + torch.cumsum(delta, dim=1) - 0.5 * delta
    # densities from transparent to opaque, some rays with a sharp surface
    sigma = torch.exp(4.0 * torch.randn(n_rays, s, generator=g, dtype=torch.float64)) * 0.5
    rgb = torch.rand(n_rays, s, 3, generator=g, dtype=torch.float64)
    valid = torch.arange(s)[None, :] < counts[:, None]
    sigma = torch.where(valid, sigma, 0.0)
    near = torch.full((n_rays,), 0.5, dtype=torch.float64)
    far = t[:, -1] + delta[:, -1]
    ray = torch.repeat_interleave(torch.arange(n_rays), counts)
    return {"sigma": sigma, "rgb": rgb, "t": t, "delta": delta, "valid": valid, "ray": ray, "near": near, "far": far}


SHAPES = [(1, 1, False), (5, 3, True), (40, 24, True), (64, 96, False)]


@pytest.mark.parametrize("n_rays, max_samples, empty", SHAPES)
def test_every_output_agrees_with_the_dense_reference(n_rays, max_samples, empty):
    r = _rays(n_rays + max_samples, n_rays, max_samples, empty)
    v, ray = r["valid"], r["ray"]
    background = torch.full((n_rays, 3), 0.3, dtype=torch.float64)
    dense = volume.volume_render(r["rgb"], r["sigma"], r["t"], r["delta"], r["near"], r["far"], background)

    sigma, delta, t, rgb = r["sigma"][v], r["delta"][v], r["t"][v], r["rgb"][v]
    w, trans, optical = packed.compositing_weights(sigma, delta, ray, n_rays)
    np.testing.assert_allclose(w, dense["weights"][v], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(trans, volume.transmittance(r["sigma"], r["delta"])[v], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(optical, (r["sigma"] * r["delta"])[v])
    acc = packed.sum_per_ray(w, ray, n_rays)
    np.testing.assert_allclose(acc, dense["accumulation"], rtol=1e-9, atol=1e-12)
    colour = packed.sum_per_ray(w[:, None] * rgb, ray, n_rays) + (1.0 - acc)[:, None] * background
    np.testing.assert_allclose(colour, dense["rgb"], rtol=1e-9, atol=1e-12)

    weighted = dense["accumulation"] > 1e-6  # the two differ only in the threshold for "no weight"
    depth = packed.expected_depth(w, t, ray, acc, r["near"], r["far"])
    np.testing.assert_allclose(depth[weighted], dense["depth"][weighted], rtol=1e-9)
    np.testing.assert_allclose(depth[~weighted], r["far"][~weighted])

    cum = packed.inclusive_cumsum(w, ray, n_rays)
    np.testing.assert_allclose(cum, torch.cumsum(dense["weights"], dim=1)[v], rtol=1e-9, atol=1e-12)
    spread = packed.depth_spread(cum, acc, t, ray, r["far"])
    np.testing.assert_allclose(spread, dense["depth_spread"], rtol=1e-9, atol=1e-12)
    median = packed.weight_quantile(cum, torch.ones(n_rays, dtype=torch.float64), t, ray, 0.5, r["far"])
    np.testing.assert_allclose(median, dense["depth_median"], rtol=1e-9)


def test_the_interpolated_median_against_a_loop_over_samples():
    n_rays = 60
    r = _rays(7, n_rays, 32)
    v, ray = r["valid"], r["ray"]
    sigma, delta, t = r["sigma"][v], r["delta"][v], r["t"][v]
    w, trans, _ = packed.compositing_weights(sigma, delta, ray, n_rays)
    got = packed.interpolated_median_depth(
        packed.inclusive_cumsum(w, ray, n_rays), trans, sigma, t, delta, ray, r["far"]
    )
    dense_median = volume.median_depth(volume.compositing_weights(r["sigma"], r["delta"]), r["t"], r["far"])
    n_crossing = 0
    for k in range(n_rays):
        s, d, tt = r["sigma"][k].tolist(), r["delta"][k].tolist(), r["t"][k].tolist()
        optical_before, accumulated, expected = 0.0, 0.0, float(r["far"][k])
        for i in range(int(v[k].sum())):
            trans_i = math.exp(-optical_before)
            accumulated += trans_i * (1.0 - math.exp(-s[i] * d[i]))
            if accumulated >= 0.5:  # crossing inside sample i: T (1 − exp(−σ x)) = 0.5 − (1 − T)
                x = min(max(math.log(2.0 * trans_i) / max(s[i], 1e-10), 0.0), d[i])
                expected = tt[i] - 0.5 * d[i] + x
                n_crossing += 1
                assert abs(expected - float(dense_median[k])) <= 0.5 * d[i] + 1e-12  # within the dense median's sample
                break
            optical_before += s[i] * d[i]
        assert float(got[k]) == pytest.approx(expected, rel=1e-9), k
    assert 10 < n_crossing < n_rays  # both kinds of rays are there


def test_gradients_agree_with_the_dense_reference():
    n_rays = 12
    r = _rays(3, n_rays, 16, empty=False)
    v, ray = r["valid"], r["ray"]
    sigma_dense = r["sigma"].clone().requires_grad_(True)
    rgb_dense = r["rgb"].clone().requires_grad_(True)
    background = torch.zeros(n_rays, 3, dtype=torch.float64)
    out = volume.volume_render(rgb_dense, sigma_dense, r["t"], r["delta"], r["near"], r["far"], background)
    target = torch.rand(n_rays, 3, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    ((out["rgb"] - target) ** 2).sum().backward()

    sigma = r["sigma"][v].clone().requires_grad_(True)
    rgb = r["rgb"][v].clone().requires_grad_(True)
    w, _, _ = packed.compositing_weights(sigma, r["delta"][v], ray, n_rays)
    colour = packed.sum_per_ray(w[:, None] * rgb, ray, n_rays)
    ((colour - target) ** 2).sum().backward()
    np.testing.assert_allclose(sigma.grad, sigma_dense.grad[v], rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(rgb.grad, rgb_dense.grad[v], rtol=1e-8, atol=1e-12)


def test_exclusive_cumsum_and_sum_per_ray_by_hand():
    values = torch.tensor([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    ray = torch.tensor([0, 0, 0, 2, 2, 3])  # ray 1 has no samples
    np.testing.assert_allclose(packed.exclusive_cumsum(values, ray, 4), [0, 1, 3, 0, 4, 0])
    np.testing.assert_allclose(packed.sum_per_ray(values, ray, 4), [6, 0, 9, 6])


def test_distortion_loss_against_the_double_sum():
    gen = torch.Generator().manual_seed(3)
    counts = [5, 1, 0, 9]
    ray = torch.repeat_interleave(torch.arange(4), torch.tensor(counts))
    delta = torch.rand(len(ray), generator=gen) * 0.1 + 0.01
    t = torch.cat([torch.cumsum(delta[ray == r], 0) for r in range(4)])
    w = torch.rand(len(ray), generator=gen) * 0.3
    expected = 0.0
    for r in range(4):
        wr, tr, dr = w[ray == r].double(), t[ray == r].double(), delta[ray == r].double()
        expected += float(
            (wr[:, None] * wr[None, :] * (tr[:, None] - tr[None, :]).abs()).sum() + (wr * wr * dr).sum() / 3
        )
    assert float(packed.distortion_loss(w, t, delta, ray, 4)) == pytest.approx(expected / 4, rel=1e-5)
    # a thin opaque surface costs less than the same weight spread over a slab
    thin = packed.distortion_loss(
        torch.tensor([0.9]), torch.tensor([1.0]), torch.tensor([0.01]), torch.zeros(1, dtype=torch.long), 1
    )
    slab = packed.distortion_loss(
        torch.full((9,), 0.1), torch.linspace(0.9, 1.1, 9), torch.full((9,), 0.025), torch.zeros(9, dtype=torch.long), 1
    )
    assert float(thin) < float(slab)
