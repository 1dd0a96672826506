"""The language head: trilinear look-up against a direct formula, unit outputs, sparse grid gradients, fitting."""

import numpy as np
import pytest
import torch

from nerftwin.errors import InputError
from nerftwin.field.language import LanguageConfig, LanguageField
from nerftwin.field.sparse_grid import trilinear_lookup

pytestmark = pytest.mark.usefixtures("one_thread")  # tests/conftest.py: one torch thread


def test_trilinear_lookup_reproduces_a_linear_function():
    shape = (4, 5, 6)
    i, j, k = np.meshgrid(*[np.arange(s) for s in shape], indexing="ij")
    table = torch.tensor((2.0 * i + 3.0 * j - k).reshape(-1, 1), dtype=torch.float32)
    u = torch.tensor([[0.0, 0.0, 0.0], [1.25, 3.5, 4.75], [3.0, 4.0, 5.0], [9.0, -1.0, 2.5]])
    index, weights = trilinear_lookup(u, shape)
    value = (table[index][..., 0] * weights).sum(dim=1)
    clamped = torch.tensor([[0.0, 0.0, 0.0], [1.25, 3.5, 4.75], [3.0, 4.0, 5.0], [3.0, 0.0, 2.5]])
    expected = 2 * clamped[:, 0] + 3 * clamped[:, 1] - clamped[:, 2]
    torch.testing.assert_close(value, expected)
    torch.testing.assert_close(weights.sum(dim=1), torch.ones(4))


def test_head_outputs_unit_vectors_with_sparse_grid_gradients():
    head = LanguageField(LanguageConfig(resolutions=(4, 8), features=2, hidden=16), 5, [-1, -1, -1], [1, 1, 1])
    x = torch.rand(7, 3) * 2 - 1
    out = head(x, torch.full((7,), 0.3))
    assert out.shape == (7, 5)
    torch.testing.assert_close(out.norm(dim=1), torch.ones(7))
    assert head.features(x).shape == (7, 4)
    out.sum().backward()
    assert all(g.grad is not None and g.grad.is_sparse for g in head.grids)
    contracted = LanguageField(LanguageConfig(resolutions=(4,)), 3, [-1, -1, -1], [1, 1, 1], contraction="linf")
    assert contracted.box_max.tolist() == [2.0, 2.0, 2.0]
    assert contracted(torch.tensor([[50.0, 0.0, 0.0]]), torch.ones(1)).shape == (1, 3)
    with pytest.raises(InputError):
        LanguageConfig(resolutions=(1,))


def test_head_learns_a_field_that_depends_on_position_and_scale():
    # target: e0 for x < 0, e1 for x ≥ 0 at small scales, e2 everywhere at large scales
    from nerftwin.field.fast import MultiOptimizer
    from nerftwin.field.sparse_grid import LazyAdam

    torch.manual_seed(0)
    head = LanguageField(LanguageConfig(resolutions=(8, 16), features=4, hidden=32), 3, [-1, -1, -1], [1, 1, 1])
    head.set_scale_stats(torch.log(torch.tensor([0.1, 1.0])))
    opt = MultiOptimizer(
        [LazyAdam([{"params": head.grid_parameters(), "lr": 0.05}]), torch.optim.Adam(head.mlp_parameters(), lr=5e-3)]
    )

    def batch(n=512):
        x = torch.rand(n, 3) * 2 - 1
        big = torch.rand(n) < 0.5
        scale = torch.where(big, torch.tensor(1.0), torch.tensor(0.1))
        target = torch.zeros(n, 3)
        target[~big & (x[:, 0] < 0), 0] = 1
        target[~big & (x[:, 0] >= 0), 1] = 1
        target[big, 2] = 1
        return x, scale, target

    for _ in range(300):
        x, s, t = batch()
        loss = (1 - (head(x, s) * t).sum(dim=1)).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    x, s, t = batch(2000)
    with torch.no_grad():
        agree = (head(x, s).argmax(dim=1) == t.argmax(dim=1)).float()
    far = x[:, 0].abs() > 0.15  # away from the boundary at x = 0 (grid spacing 2/15)
    assert agree[far].mean() > 0.97
