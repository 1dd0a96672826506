"""Positional encoding γ(p) (NeRF, 004 Eq. 11): each coordinate mapped to sines and cosines."""

from __future__ import annotations

import math

import torch
from torch import nn

from nerftwin.errors import InputError


def positional_encoding(x: torch.Tensor, n_freqs: int, include_input: bool = True) -> torch.Tensor:
    """γ(p) = (sin(2⁰πp), cos(2⁰πp), …, sin(2^{L−1}πp), cos(2^{L−1}πp)) per coordinate.

    Args:
        x: (N, D) coordinates.
        n_freqs: L, the number of frequency bands (10 for position, 4 for direction in NeRF).
        include_input: prepend ``x`` itself (as NeRF's code does), giving D·(1 + 2L) values.

    Returns:
        (N, D·2L) or (N, D·(1 + 2L)), ordered [x, sin(band 0), cos(band 0), sin(band 1), …] with
        the D coordinates innermost.
    """
    if n_freqs < 0:
        raise InputError(f"the number of frequency bands must be ≥ 0, got {n_freqs}")
    parts = [x] if include_input else []
    if n_freqs:
        bands = (2.0 ** torch.arange(n_freqs, dtype=x.dtype, device=x.device)) * math.pi  # (L,)
        scaled = x[:, None, :] * bands[:, None]  # (N, L, D)
        trig = torch.stack([torch.sin(scaled), torch.cos(scaled)], dim=2)  # (N, L, 2, D)
        parts.append(trig.reshape(len(x), -1))
    if not parts:
        raise InputError("positional encoding with no bands and no input is empty")
    return torch.cat(parts, dim=-1)


class PositionalEncoding(nn.Module):
    """Module wrapper of ``positional_encoding`` that knows its output width."""

    def __init__(self, in_dim: int, n_freqs: int, include_input: bool = True) -> None:
        super().__init__()
        self.in_dim, self.n_freqs, self.include_input = in_dim, n_freqs, include_input
        self.out_dim = in_dim * (2 * n_freqs + (1 if include_input else 0))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(N, in_dim) → (N, out_dim)."""
        return positional_encoding(x, self.n_freqs, self.include_input)
