"""The reference NeRF (Mildenhall et al. 2020; 003 §3.3, 004 §2.2): coarse and fine MLPs.

Each network: γ(x) (L = 10) → 8 ReLU layers of 256 with γ(x) concatenated again after layer 4 →
density σ (ReLU) and a 256-wide feature → [feature, γ(d)] (L = 4) → 128 ReLU → rgb (sigmoid).
Rendering: ``n_coarse`` stratified samples through the coarse network, ``n_fine`` more drawn from
its weights (hierarchical sampling), and the fine network on all of them (004 Eq. 12 supervises
both). Trained with Adam at 5e-4 decaying exponentially (``train.trainer.TrainConfig``).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from nerftwin.errors import InputError
from nerftwin.field.encodings import PositionalEncoding
from nerftwin.render.contraction import contract
from nerftwin.render.model import RadianceModel
from nerftwin.render.samplers import (
    bin_edges,
    filter_weights,
    merge_samples,
    sample_deltas,
    sample_pdf,
    stratified_samples,
)
from nerftwin.render.volume import volume_render

DENSITY_ACTIVATIONS = ("relu", "softplus")
SIGMA_BIAS_INIT = 0.1
"""Initial bias of the raw density (per unit length of the normalised frame)."""


@dataclass
class VanillaConfig:
    """Configuration of the reference NeRF (defaults: the original paper)."""

    n_layers: int = 8
    """Layers of the density trunk."""
    width: int = 256
    """Width of the trunk layers."""
    skip_layer: int = 4
    """γ(x) is concatenated to the output of this trunk layer (0-based); -1 for no skip."""
    pos_freqs: int = 10
    """Frequency bands L of the position encoding (004 Eq. 11)."""
    dir_freqs: int = 4
    """Frequency bands L of the view-direction encoding."""
    view_width: int = 128
    """Width of the view-dependent colour layer."""
    n_coarse: int = 64
    """Stratified samples per ray through the coarse network."""
    n_fine: int = 128
    """Importance samples per ray added for the fine network (0: coarse network only)."""
    density_activation: str = "relu"
    """Activation turning the raw density into σ ≥ 0: relu (original) or softplus."""
    weight_filter: bool = True
    """Max-and-blur the coarse weights before resampling (mip-NeRF), so fine samples straddle the
    surface instead of landing up to half a coarse interval behind it; False: the original NeRF."""

    def __post_init__(self) -> None:
        if self.n_layers < 1 or self.width < 1 or self.view_width < 1:
            raise InputError("n_layers, width and view_width must be at least 1")
        if self.skip_layer != -1 and not 0 <= self.skip_layer < self.n_layers - 1:
            raise InputError(f"skip_layer must be -1 or in 0..{self.n_layers - 2}, got {self.skip_layer}")
        if self.n_coarse < 1 or self.n_fine < 0:
            raise InputError("need n_coarse ≥ 1 and n_fine ≥ 0")
        if self.pos_freqs < 0 or self.dir_freqs < 0:
            raise InputError("pos_freqs and dir_freqs must be ≥ 0")
        if self.density_activation not in DENSITY_ACTIVATIONS:
            raise InputError(f"density_activation must be one of {', '.join(DENSITY_ACTIVATIONS)}")


class NeRFMLP(nn.Module):
    """One NeRF network, a ``Field``: points in the normalised frame → (rgb, σ).

    With a contraction, points are contracted first and halved, so the encoding sees [−1, 1]³.
    """

    def __init__(self, config: VanillaConfig, contraction: str = "none") -> None:
        super().__init__()
        self.config, self.contraction = config, contraction
        self.pos_encoding = PositionalEncoding(3, config.pos_freqs)
        self.dir_encoding = PositionalEncoding(3, config.dir_freqs)
        in_dim, width = self.pos_encoding.out_dim, config.width
        layers = []
        for i in range(config.n_layers):
            fan_in = in_dim if i == 0 else width + (in_dim if i - 1 == config.skip_layer else 0)
            layers.append(nn.Linear(fan_in, width))
        self.trunk = nn.ModuleList(layers)
        self.sigma_head = nn.Linear(width, 1)
        self.feature = nn.Linear(width, width)
        self.view = nn.Linear(width + self.dir_encoding.out_dim, config.view_width)
        self.rgb_head = nn.Linear(config.view_width, 3)
        # a positive density bias: with PyTorch's default init the raw density is nearly constant
        # over space, and a negative constant would leave a ReLU density dead from the first step
        nn.init.constant_(self.sigma_head.bias, SIGMA_BIAS_INIT)

    def _trunk(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        if self.contraction != "none":
            x = 0.5 * contract(x, self.contraction)
        encoded = self.pos_encoding(x)
        h = encoded
        for i, layer in enumerate(self.trunk):
            h = torch.relu(layer(h))
            if i == self.config.skip_layer:
                h = torch.cat([encoded, h], dim=-1)
        raw = self.sigma_head(h)[:, 0]
        sigma = torch.relu(raw) if self.config.density_activation == "relu" else nn.functional.softplus(raw)
        return h, sigma

    def density(self, x: torch.Tensor) -> torch.Tensor:
        """x: (N, 3) → σ (N,)."""
        return self._trunk(x)[1]

    def forward(self, x: torch.Tensor, d: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """x: (N, 3) points, d: (N, 3) unit directions → rgb (N, 3) in [0, 1], σ (N,)."""
        h, sigma = self._trunk(x)
        h = torch.cat([self.feature(h), self.dir_encoding(d)], dim=-1)
        rgb = torch.sigmoid(self.rgb_head(torch.relu(self.view(h))))
        return rgb, sigma


def _query(
    field: NeRFMLP, origins: torch.Tensor, directions: torch.Tensor, t: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Evaluate ``field`` at samples t (R, S) → rgb (R, S, 3), σ (R, S)."""
    r, s = t.shape
    points = origins[:, None, :] + t[..., None] * directions[:, None, :]
    dirs = directions[:, None, :].expand(r, s, 3)
    rgb, sigma = field(points.reshape(-1, 3), dirs.reshape(-1, 3))
    return rgb.reshape(r, s, 3), sigma.reshape(r, s)


class VanillaNeRF(RadianceModel):
    """Coarse + fine NeRF with hierarchical sampling (the reference model, ``--model vanilla``)."""

    name = "vanilla"

    def __init__(self, config: VanillaConfig, contraction: str = "none") -> None:
        super().__init__()
        self.config = config
        self.coarse = NeRFMLP(config, contraction)
        self.fine = NeRFMLP(config, contraction) if config.n_fine > 0 else None

    @property
    def field(self) -> NeRFMLP:
        """The fine network (the coarse one when ``n_fine`` is 0)."""
        return self.fine if self.fine is not None else self.coarse

    def render_rays(
        self,
        origins: torch.Tensor,
        directions: torch.Tensor,
        near: torch.Tensor,
        far: torch.Tensor,
        background: torch.Tensor,
        spacing: str = "linear",
        perturb: bool = False,
        generator: torch.Generator | None = None,
    ) -> dict[str, torch.Tensor]:
        """See ``RadianceModel.render_rays``; adds "rgb_coarse" and "accumulation_coarse"."""
        t_coarse = stratified_samples(near, far, self.config.n_coarse, perturb, generator, spacing)
        rgb, sigma = _query(self.coarse, origins, directions, t_coarse)
        coarse = volume_render(rgb, sigma, t_coarse, sample_deltas(t_coarse, far), near, far, background)
        if self.fine is None:
            return {**coarse, "t": t_coarse}
        weights = filter_weights(coarse["weights"]) if self.config.weight_filter else coarse["weights"]
        t_fine = sample_pdf(bin_edges(t_coarse, near, far), weights, self.config.n_fine, perturb, generator)
        t_all = merge_samples(t_coarse, t_fine)
        rgb, sigma = _query(self.fine, origins, directions, t_all)
        fine = volume_render(rgb, sigma, t_all, sample_deltas(t_all, far), near, far, background)
        return {**fine, "t": t_all, "rgb_coarse": coarse["rgb"], "accumulation_coarse": coarse["accumulation"]}
