"""Positional encoding (004 Eq. 11) and scene contraction (002 Eq. 2): hand-computed values."""

import math

import pytest
import torch
from engine_fixtures import one_thread  # noqa: F401 (autouse fixture)

from nerftwin.errors import InputError
from nerftwin.field.encodings import PositionalEncoding, positional_encoding
from nerftwin.render.contraction import contract


def test_positional_encoding_hand_values():
    x = torch.tensor([[0.25, -0.5]], dtype=torch.float64)
    out = positional_encoding(x, 2)
    # [x, sin(π x), cos(π x), sin(2π x), cos(2π x)], coordinates innermost
    expected = [
        0.25,
        -0.5,
        math.sin(math.pi / 4),
        math.sin(-math.pi / 2),
        math.cos(math.pi / 4),
        math.cos(-math.pi / 2),
        math.sin(math.pi / 2),
        math.sin(-math.pi),
        math.cos(math.pi / 2),
        math.cos(-math.pi),
    ]
    assert torch.allclose(out[0], torch.tensor(expected, dtype=torch.float64), atol=1e-12)


def test_positional_encoding_shapes_and_errors():
    enc = PositionalEncoding(3, 10)
    assert enc.out_dim == 63 and enc(torch.zeros(5, 3)).shape == (5, 63)
    assert PositionalEncoding(3, 4, include_input=False)(torch.zeros(2, 3)).shape == (2, 24)
    assert positional_encoding(torch.ones(4, 3), 0).shape == (4, 3)
    with pytest.raises(InputError):
        positional_encoding(torch.zeros(1, 3), -1)
    with pytest.raises(InputError):
        positional_encoding(torch.zeros(1, 3), 0, include_input=False)


def test_contraction_l2_hand_values():
    x = torch.tensor([[0.3, -0.2, 0.1], [2.0, 0.0, 0.0], [3.0, 4.0, 0.0]])
    out = contract(x, "l2")
    assert torch.allclose(out[0], x[0])  # inside the unit ball: unchanged
    assert torch.allclose(out[1], torch.tensor([1.5, 0.0, 0.0]))  # (2 - 1/2) * e_x
    assert torch.allclose(out[2], torch.tensor([1.8 * 0.6, 1.8 * 0.8, 0.0]))  # (2 - 1/5) * x/5


def test_contraction_linf_keeps_the_cube():
    x = torch.tensor([[0.9, -1.0, 0.5], [2.0, 1.0, 0.0]])
    out = contract(x, "linf")
    assert torch.allclose(out[0], x[0])
    assert torch.allclose(out[1], torch.tensor([1.5, 0.75, 0.0]))  # (2 - 1/2) * x/2


@pytest.mark.parametrize("kind", ["l2", "linf"])
def test_contraction_bounded_continuous_and_differentiable(kind):
    far = torch.tensor([[1e6, -3e5, 2e4]])
    assert float(torch.linalg.vector_norm(contract(far, kind), ord=2 if kind == "l2" else float("inf"))) < 2.0
    edge = torch.tensor([[1.0, 0.0, 0.0]])
    assert torch.allclose(contract(edge * (1 + 1e-6), kind), edge, atol=1e-5)
    x = torch.tensor([[3.0, 1.0, -2.0]], requires_grad=True)
    contract(x, kind).sum().backward()
    assert torch.isfinite(x.grad).all()
    assert torch.equal(contract(far, "none"), far)
    with pytest.raises(InputError):
        contract(far, "l1")
