"""The fast default model: explicit voxel grids with an occupancy grid, made for CPUs.

A density grid (one value per grid point, softplus after trilinear interpolation, as DVGO) and a
colour grid (spherical-harmonic coefficients per grid point, degree 0–2, sigmoid after evaluation,
as Plenoxels) over the scene box, with:

- **empty-space skipping**: samples are only taken where an occupancy grid, refreshed from the
  density every few steps and dilated by one cell, says something may be;
- **early ray termination**: a cheap no-gradient density pass finds where each ray's
  transmittance falls below ``termination``; only samples before that are evaluated with gradients;
- **C kernels** (bounded grids on the CPU): rendering without gradients ray by ray, and a training step's
  march and pass 1, by ``render.grid_march`` (the same samples and outputs; the PyTorch code below is
  their reference and fallback);
- **coarse-to-fine**: the grids start coarse and are upsampled (trilinearly) at chosen steps;
- **sparse updates**: grid look-ups (``field.sparse_grid.gather_trilinear``) return sparse
  gradients and ``LazyAdam`` updates only the grid points a batch touched;
- **total-variation** regularisation of the density on a random subset of grid points, and an
  L1 sparsity penalty on the samples' optical thickness.

Samples are *packed* (a flat list with their ray index), so a ray costs what it crosses, not a
fixed sample count. Points are in the trainer's normalised frame; with scene contraction the grid
covers the contracted cube [−2, 2]³ and samples are spaced evenly in contracted space.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from nerftwin.errors import InputError
from nerftwin.field.sparse_grid import LazyAdam, gather_trilinear, grid_shape, trilinear_lookup
from nerftwin.render import grid_march, packed
from nerftwin.render.contraction import contract
from nerftwin.render.model import RadianceModel
from nerftwin.render.samplers import ray_aabb

SEGMENT = 4
"""Samples per segment of the two-level march (a segment is skipped when its neighbourhood is empty)."""
COLOUR_MIN_WEIGHT = 1e-4
"""Without gradients, samples of smaller weight skip the colour look-up (their share of a pixel is below it)."""
SH_C0 = 0.28209479177387814
SH_C1 = 0.4886025119029199
SH_C2 = (1.0925484305920792, -1.0925484305920792, 0.31539156525252005, -1.0925484305920792, 0.5462742152960396)


def sh_basis(d: torch.Tensor, degree: int) -> torch.Tensor:
    """Real spherical harmonics up to ``degree`` (0, 1 or 2) at unit directions d (N, 3) → (N, (degree+1)²)."""
    x, y, z = d[:, 0], d[:, 1], d[:, 2]
    out = [torch.full_like(x, SH_C0)]
    if degree >= 1:
        out += [-SH_C1 * y, SH_C1 * z, -SH_C1 * x]
    if degree >= 2:
        out += [
            SH_C2[0] * x * y,
            SH_C2[1] * y * z,
            SH_C2[2] * (2 * z * z - x * x - y * y),
            SH_C2[3] * x * z,
            SH_C2[4] * (x * x - y * y),
        ]
    return torch.stack(out, dim=-1)


@dataclass
class FastConfig:
    """Configuration of the fast grid model (defaults tuned on 2 CPU cores)."""

    resolution: int = 160
    """Final grid points along the longest side of the box."""
    resolution_start: int = 32
    """Grid points along the longest side at the start (coarse-to-fine; 32 rather than 48: a third
    fewer samples per ray while the occupancy is still full, and better PSNR per step)."""
    upsample_steps: tuple[int, ...] = (200, 500, 1000)
    """Steps at which the grid grows; the sizes are geometric from start to final."""
    sh_degree: int = 1
    """Spherical-harmonic degree of the colour (0: view-independent; 1 or 2: view-dependent)."""
    step_ratio: float = 0.5
    """Sample spacing along rays as a fraction of the grid spacing."""
    init_alpha: float = 0.01
    """Opacity of one sample step everywhere at the start."""
    occupancy_alpha: float = 0.05
    """A grid point is occupied while one sample step there is at least this opaque (from
    ``occupancy_start`` on): five times ``init_alpha``, so what has not grown since the start is
    pruned (a threshold below the initial opacity never clears the fog in front of a green screen)."""
    occupancy_every: int = 16
    """Refresh the occupancy grid every this many steps."""
    occupancy_start: int = 48
    """No occupancy refresh before this step (everything is sampled while the geometry forms)."""
    clear_empty: bool = True
    """At each refresh, lower the density of grid points left out of the occupancy to a tenth of
    ``occupancy_alpha`` per step, so ``density()`` (exports) agrees with what rendering samples."""
    termination: float = 1e-3
    """Samples behind the point where transmittance drops below this are skipped."""
    density_lr: float = 0.1
    """Learning rate of the density grid."""
    colour_lr: float = 0.05
    """Learning rate of the colour grid."""
    tv_density: float = 1e-6
    """Weight of the density total-variation loss."""
    tv_points: int = 16384
    """Grid points per step on which the total variation is evaluated."""
    sparsity: float = 1e-4
    """Weight of an L1 penalty on each sample's optical thickness σδ: empties space the images do
    not need (without it, free space in front of a same-coloured background never clears)."""
    sparsity_mean: str = "sample"
    """How the sparsity penalty averages σδ: over samples ("sample") or each ray's sum over rays ("ray")."""
    background_lr: float = 0.01
    """Learning rate of the learned background colour (its logit), when training with one."""
    distortion: float = 0.0
    """Weight of mip-NeRF 360's distortion loss (``distortion_loss``): pulls each ray's weight into
    a thin surface instead of a semi-transparent slab (0: off)."""
    distortion_start: int = 0
    """The distortion loss is applied from this step on (0: from the start): once the geometry has
    formed, so it sharpens surfaces instead of collapsing the initial fog onto the cameras."""
    keep_faces: bool = True
    """Never prune the grid points on the box's faces (bounded scenes): a fixed background leaves
    the world beyond the box to be painted there, which needs time to grow past ``occupancy_alpha``."""
    density_per_voxel: bool = True
    """Measure the raw density in units of the final grid spacing (σ = softplus(raw + shift) /
    spacing), so surfaces become opaque in ~100 steps; False: per unit of the normalised frame."""

    def __post_init__(self) -> None:
        if isinstance(self.upsample_steps, (list, str)):
            steps = self.upsample_steps.split(",") if isinstance(self.upsample_steps, str) else self.upsample_steps
            self.upsample_steps = tuple(int(s) for s in steps if str(s).strip())
        if not 4 <= self.resolution_start <= self.resolution:
            raise InputError(
                f"need 4 ≤ resolution_start ≤ resolution, got {self.resolution_start} and {self.resolution}"
            )
        if self.sh_degree not in (0, 1, 2):
            raise InputError(f"sh_degree must be 0, 1 or 2, got {self.sh_degree}")
        if not 0 < self.step_ratio <= 2:
            raise InputError(f"step_ratio must be in (0, 2], got {self.step_ratio}")
        if not 0 < self.init_alpha < 1 or not 0 <= self.occupancy_alpha < 1 or not 0 <= self.termination < 1:
            raise InputError("init_alpha, occupancy_alpha and termination must lie in [0, 1)")
        if self.occupancy_every < 1:
            raise InputError("occupancy_every must be at least 1")
        if self.sparsity_mean not in ("sample", "ray"):
            raise InputError(f"sparsity_mean must be sample or ray, got {self.sparsity_mean!r}")


def _resolution_schedule(config: FastConfig) -> list[int]:
    """Grid resolution after each upsampling step (geometric from start to final)."""
    n = len(config.upsample_steps)
    if n == 0:
        return [config.resolution]
    ratio = (config.resolution / config.resolution_start) ** (1.0 / n)
    return [int(round(config.resolution_start * ratio**k)) for k in range(n)] + [config.resolution]


class MultiOptimizer(torch.optim.Optimizer):
    """Several optimisers stepped together (SparseAdam for grids, Adam for dense parameters)."""

    def __init__(self, optimizers: list[torch.optim.Optimizer]) -> None:  # noqa: D107 - no super().__init__ on purpose
        self.optimizers = optimizers
        self.defaults: dict[str, Any] = {}
        self.state = {}  # type: ignore[assignment]

    @property
    def param_groups(self) -> list[dict[str, Any]]:  # type: ignore[override]
        return [group for opt in self.optimizers for group in opt.param_groups]

    def zero_grad(self, set_to_none: bool = True) -> None:
        for opt in self.optimizers:
            opt.zero_grad(set_to_none=set_to_none)

    def step(self, closure: Any = None) -> None:  # type: ignore[override]
        for opt in self.optimizers:
            opt.step()

    def state_dict(self) -> dict[str, Any]:  # type: ignore[override]
        return {"optimizers": [opt.state_dict() for opt in self.optimizers]}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:  # type: ignore[override]
        for opt, state in zip(self.optimizers, state_dict["optimizers"]):
            opt.load_state_dict(state)


class FastField(nn.Module):
    """Density and SH-colour grids over a box; answers ``density(x)`` and ``(rgb, sigma) = field(x, d)``."""

    def __init__(self, config: FastConfig, contraction: str = "none") -> None:
        super().__init__()
        self.config = config
        self.contraction = contraction
        extent = 2.0 if contraction != "none" else 1.0
        self.register_buffer("box_min", torch.full((3,), -extent))
        self.register_buffer("box_max", torch.full((3,), extent))
        self.register_buffer(
            "shape", torch.tensor(grid_shape(self.box_max - self.box_min, config.resolution_start, minimum=4))
        )
        self.n_sh = (config.sh_degree + 1) ** 2
        n = int(self.shape.prod())
        self.density_grid = nn.Parameter(torch.zeros(n, 1))
        self.colour_grid = nn.Parameter(torch.zeros(n, 3 * self.n_sh))
        self.register_buffer("occupancy", torch.ones(tuple(self.shape.tolist()), dtype=torch.bool))
        self.register_buffer("occupied_box", torch.stack([self.box_min.clone(), self.box_max.clone()]))

    # ------------------------------------------------------------------ geometry of the grid
    def set_box(self, box_min: torch.Tensor, box_max: torch.Tensor) -> None:
        """Fit the grid to a tighter box (bounded scenes; before training)."""
        if self.contraction != "none":
            return
        self.box_min.copy_(torch.as_tensor(box_min, dtype=torch.float32))
        self.box_max.copy_(torch.as_tensor(box_max, dtype=torch.float32))
        self._resize(
            grid_shape(self.box_max - self.box_min, int(round(self._longest_resolution())), minimum=4),
            interpolate=False,
        )
        self.occupied_box.copy_(torch.stack([self.box_min, self.box_max]))

    def _longest_resolution(self) -> int:
        return int(self.shape.max())

    @property
    def spacing(self) -> float:
        """Distance between neighbouring grid points (in grid coordinates: model or contracted frame)."""
        return float(((self.box_max - self.box_min) / (self.shape - 1)).max())

    @property
    def step_size(self) -> float:
        """Sample spacing in grid coordinates."""
        return self.config.step_ratio * self.spacing

    def _unit(self) -> float:
        """σ per unit of softplus: one over the final grid spacing (``density_per_voxel``), else 1.

        In voxel units a raw value of about 10 is opaque at every resolution, so Adam at
        ``density_lr`` 0.1 makes a surface in ~100 steps; per unit of the normalised frame the
        same surface needs raw values in the hundreds (thousands of steps: the hazy tabletop).
        """
        if not self.config.density_per_voxel:
            return 1.0
        return (self.config.resolution - 1) / float((self.box_max - self.box_min).max())

    def _shift(self) -> float:
        """Density offset so that a zero grid value has opacity ``init_alpha`` per step."""
        sigma0 = -math.log(1.0 - self.config.init_alpha) / self.step_size
        return math.log(math.expm1(sigma0 / self._unit()))

    def sigma(self, raw: torch.Tensor, shift: float | None = None) -> torch.Tensor:
        """Density (per unit of the grid frame) of interpolated raw grid values (any shape)."""
        return F.softplus(raw + (self._shift() if shift is None else shift)) * self._unit()

    def raw_for(self, sigma: torch.Tensor | float) -> torch.Tensor:
        """The raw grid value whose density is ``sigma`` (inverse of ``sigma``; same shape, the grid's dtype)."""
        sigma = torch.as_tensor(sigma, dtype=self.density_grid.dtype, device=self.density_grid.device)
        return torch.log(torch.expm1((sigma / self._unit()).clamp_min(1e-12))) - self._shift()

    def to_grid(self, x: torch.Tensor) -> torch.Tensor:
        """Points (N, 3) in the normalised frame → contracted (if any) grid-frame points (N, 3)."""
        return contract(x, self.contraction) if self.contraction != "none" else x

    def _corners(self, g: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Flat indices (N, 8) and trilinear weights (N, 8) of grid-frame points g (N, 3)."""
        shape = self.shape.to(g.device)
        u = (g - self.box_min) / (self.box_max - self.box_min) * (shape - 1)
        return trilinear_lookup(u, tuple(int(n) for n in self.shape))

    def _interp(self, table: torch.Tensor, index: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
        return gather_trilinear(table, index, weights)

    @torch.no_grad()
    def raw_density_sampled(self, g: torch.Tensor) -> torch.Tensor:
        """(N,) interpolated raw density at grid-frame points g (N, 3), without gradient.

        One fused ``grid_sample`` over the density grid seen as a (1, 1, X, Y, Z) volume: the same trilinear
        interpolation as the corner gather (coordinates clamped to the box alike), about 4× faster on a CPU.
        """
        volume = self.density_grid.detach().view(1, 1, *(int(n) for n in self.shape))
        return self._grid_sample(volume, g).view(-1)

    def _grid_sample(self, volume: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        """(1, C, 1, 1, N) trilinear values of a (1, C, X, Y, Z) ``volume`` over the box at grid-frame points g (N, 3),
        coordinates clamped to the box."""
        unit = (g - self.box_min) / (self.box_max - self.box_min) * 2.0 - 1.0
        coords = unit.flip(-1).reshape(1, 1, 1, -1, 3)  # grid_sample wants (z, y, x) for a (X, Y, Z) volume
        return F.grid_sample(volume, coords, mode="bilinear", padding_mode="border", align_corners=True)

    # ------------------------------------------------------------------ whole-grid values (a warm start)
    def grid_points(self) -> torch.Tensor:
        """(V, 3) every grid point in the grid frame, in the tables' row order (x slowest, then y, then z)."""
        axes = [
            torch.linspace(float(lo), float(hi), int(n), device=self.box_min.device)
            for lo, hi, n in zip(self.box_min, self.box_max, self.shape)
        ]
        return torch.stack(torch.meshgrid(*axes, indexing="ij"), dim=-1).reshape(-1, 3)

    @torch.no_grad()
    def values_at(self, g: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Grid-frame points g (N, 3) → density σ (N,) and colour SH coefficients (N, 3, n_sh): trilinear, no
        gradient, clamped to the box like ``raw_density_sampled``."""
        shape = tuple(int(n) for n in self.shape)
        volume = torch.cat([self.density_grid, self.colour_grid], dim=1).T.reshape(1, -1, *shape)
        table = self._grid_sample(volume, g).reshape(volume.shape[1], -1).T
        return self.sigma(table[:, 0]), table[:, 1:].reshape(-1, 3, self.n_sh)

    @torch.no_grad()
    def assign(self, sigma: torch.Tensor, coeffs: torch.Tensor, floor_sigma: float = 0.0) -> None:
        """Set every grid point's density σ (V,) (per unit of the grid frame; at least ``floor_sigma``) and SH
        coefficients (V, 3, k): the first min(k, n_sh) of its own, the rest zero."""
        self.density_grid[:, 0] = self.raw_for(sigma.clamp_min(max(floor_sigma, 1e-8)))
        k = min(coeffs.shape[2], self.n_sh)
        colour = torch.zeros(len(coeffs), 3, self.n_sh, dtype=self.colour_grid.dtype, device=self.colour_grid.device)
        colour[:, :, :k] = coeffs[:, :, :k]
        self.colour_grid.copy_(colour.reshape(len(coeffs), -1))

    # ------------------------------------------------------------------------- the field
    def density(self, x: torch.Tensor) -> torch.Tensor:
        """(N, 3) normalised-frame points → (N,) density (per unit of the grid frame)."""
        g = self.to_grid(x)
        if not (torch.is_grad_enabled() and self.density_grid.requires_grad):
            return self.sigma(self.raw_density_sampled(g))
        index, weights = self._corners(g)
        return self.sigma(self._interp(self.density_grid, index, weights)[:, 0])

    def forward(self, x: torch.Tensor, d: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(N, 3) points and unit directions → rgb (N, 3), sigma (N,)."""
        index, weights = self._corners(self.to_grid(x))
        sigma = self.sigma(self._interp(self.density_grid, index, weights)[:, 0])
        return self._colour(index, weights, d), sigma

    def _colour(self, index: torch.Tensor, weights: torch.Tensor, d: torch.Tensor) -> torch.Tensor:
        coeffs = self._interp(self.colour_grid, index, weights).view(-1, 3, self.n_sh)
        return torch.sigmoid((coeffs * sh_basis(d, self.config.sh_degree)[:, None, :]).sum(dim=-1))

    # ------------------------------------------------------------------ occupancy and growth
    def empty_sigma(self) -> float:
        """The density empty space is cleared to (``clear_empty``): a tenth of ``occupancy_alpha`` a sample step."""
        return -math.log(1.0 - 0.1 * self.config.occupancy_alpha) / self.step_size

    @torch.no_grad()
    def update_occupancy(self) -> None:
        """Occupied = a step at the grid point is ≥ ``occupancy_alpha`` opaque, dilated by one point."""
        sigma = self.sigma(self.density_grid[:, 0])
        alpha = 1.0 - torch.exp(-sigma * self.step_size)
        occ = (alpha >= self.config.occupancy_alpha).view(tuple(self.shape.tolist()))
        if self.config.keep_faces and self.contraction == "none":  # the box's faces: where the world beyond is painted
            occ[0], occ[-1], occ[:, 0], occ[:, -1], occ[:, :, 0], occ[:, :, -1] = True, True, True, True, True, True
        occ = F.max_pool3d(occ[None, None].float(), kernel_size=3, stride=1, padding=1)[0, 0] > 0
        self.occupancy = occ
        if self.config.clear_empty and self.config.occupancy_alpha > 0:
            raw = float(self.raw_for(self.empty_sigma()))
            flat = self.density_grid.data[:, 0]
            flat[~occ.reshape(-1)] = flat[~occ.reshape(-1)].clamp_max(raw)
        if occ.any():
            idx = occ.nonzero()
            spacing = (self.box_max - self.box_min) / (self.shape - 1)
            lo = self.box_min + (idx.min(dim=0).values - 1).clamp_min(0) * spacing
            hi = self.box_min + torch.minimum(idx.max(dim=0).values + 1, self.shape - 1) * spacing
            self.occupied_box = torch.stack([lo, hi])
        else:
            self.occupied_box = torch.stack([self.box_min, self.box_min])

    @torch.no_grad()
    def _resize(self, shape: tuple[int, int, int], interpolate: bool = True) -> None:
        old = tuple(self.shape.tolist())
        if tuple(shape) == old:
            return

        def grow(table: torch.Tensor) -> torch.Tensor:
            c = table.shape[1]
            if not interpolate:
                return torch.zeros(int(torch.tensor(shape).prod()), c, device=table.device)
            volume = table.T.reshape(1, c, *old)
            bigger = F.interpolate(volume, size=tuple(shape), mode="trilinear", align_corners=True)
            return bigger.reshape(c, -1).T.contiguous()

        self.density_grid = nn.Parameter(grow(self.density_grid.data))
        self.colour_grid = nn.Parameter(grow(self.colour_grid.data))
        self.shape = torch.tensor(shape, device=self.shape.device)
        self.occupancy = torch.ones(tuple(shape), dtype=torch.bool, device=self.occupancy.device)

    def upsample(self, resolution: int, occupancy: bool = True) -> None:
        """Grow the grids to ``resolution`` points along the longest side (trilinear), keeping the field;
        then refresh the occupancy (``occupancy``) or leave everything occupied."""
        old_shift = self._shift()
        self._resize(grid_shape(self.box_max - self.box_min, resolution, minimum=4))
        # keep σ (per unit length) unchanged: the density offset depends on the step size
        with torch.no_grad():
            sigma = self.sigma(self.density_grid[:, 0], old_shift)
            self.density_grid[:, 0] = self.raw_for(sigma.clamp_min(1e-8))
        if occupancy:
            self.update_occupancy()

    def _load_from_state_dict(self, state_dict: dict[str, Any], prefix: str, *args: Any, **kwargs: Any) -> None:
        # a checkpoint may hold grown grids: take its shape before copying the values
        key = prefix + "shape"
        if key in state_dict and tuple(state_dict[key].tolist()) != tuple(self.shape.tolist()):
            self._resize(tuple(int(v) for v in state_dict[key].tolist()), interpolate=False)
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    def total_variation(self, generator: torch.Generator | None = None) -> torch.Tensor:
        """Mean squared difference of the raw density with its +x, +y, +z neighbours at random grid points."""
        pairs, signs = self.tv_pairs(generator)
        return (gather_trilinear(self.density_grid, pairs, signs) ** 2).mean() * 3.0

    def tv_pairs(self, generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Flat indices (3n, 2) of ``tv_points`` random grid points and their +x, +y, +z neighbours, and signs
        (3n, 2) = (−1, 1)."""
        shape = self.shape
        device = self.density_grid.device
        n = self.config.tv_points
        i = torch.randint(0, int(shape[0]) - 1, (n,), generator=generator, device=device)
        j = torch.randint(0, int(shape[1]) - 1, (n,), generator=generator, device=device)
        k = torch.randint(0, int(shape[2]) - 1, (n,), generator=generator, device=device)
        sy, sz = int(shape[1]), int(shape[2])
        base = (i * sy + j) * sz + k
        pairs = torch.cat([torch.stack([base, base + step], dim=1) for step in (sy * sz, sz, 1)])
        signs = torch.tensor([[-1.0, 1.0]], device=device).expand(len(pairs), 2)
        return pairs, signs


class FastModel(RadianceModel):
    """The fast grid model as a ``RadianceModel`` (see the module docstring)."""

    name = "fast"

    def __init__(self, config: FastConfig, contraction: str = "none") -> None:
        super().__init__()
        self.config = config
        self.grid = FastField(config, contraction)
        self.schedule = _resolution_schedule(config)
        self.current_step = 0
        """The training step ``before_step`` was last called for."""

    @property
    def field(self) -> FastField:
        return self.grid

    def set_box(self, box_min: Any, box_max: Any) -> None:
        """Fit the grid to the scene box in the normalised frame (called by the trainer before training)."""
        self.grid.set_box(torch.as_tensor(box_min), torch.as_tensor(box_max))

    # ----------------------------------------------------------------------- training hooks
    def make_optimizer(self, lr: float) -> torch.optim.Optimizer:
        """SparseAdam for the grids at their own rates and Adam for the rest.

        Each group's ``base_lr`` is its rate at step 0; the trainer multiplies it by the schedule's
        decay, so ``lr`` (the trainer's base rate) is not used here.
        """
        grids = [
            {"params": [self.grid.density_grid], "lr": self.config.density_lr, "base_lr": self.config.density_lr},
            {"params": [self.grid.colour_grid], "lr": self.config.colour_lr, "base_lr": self.config.colour_lr},
        ]
        dense = [p for n, p in self.named_parameters() if not n.startswith("grid.") and p.requires_grad]
        opts: list[torch.optim.Optimizer] = [LazyAdam(grids, betas=(0.9, 0.99), eps=1e-15)]
        if dense:
            opts.append(
                torch.optim.Adam(
                    [{"params": dense, "lr": self.config.background_lr, "base_lr": self.config.background_lr}]
                )
            )
        return MultiOptimizer(opts)

    def growth_at(self, step: int) -> float:
        """The scheduled resolution at ``step`` over the grid's present one (1 between growths)."""
        for k, at in enumerate(self.config.upsample_steps):
            if step == at:
                return self.schedule[k + 1] / self.grid._longest_resolution()
        return 1.0

    def before_step(self, step: int, grow: bool = True) -> bool:
        """Grow the grid (unless ``grow`` is False: it then stays as it is until the next growth, which goes
        straight to that one's resolution) and refresh occupancy on schedule; True when parameters were replaced."""
        changed = False
        self.current_step = step
        for k, at in enumerate(self.config.upsample_steps):
            if step == at and grow:
                self.grid.upsample(self.schedule[k + 1], occupancy=step >= self.config.occupancy_start)
                changed = True
        if step > 0 and step >= self.config.occupancy_start and step % self.config.occupancy_every == 0 and not changed:
            self.grid.update_occupancy()
        return changed

    # ---------------------------------------------------------------------------- sampling
    def _march(
        self,
        origins: torch.Tensor,
        directions: torch.Tensor,
        near: torch.Tensor,
        far: torch.Tensor,
        perturb: bool,
        generator: torch.Generator | None,
        skip: bool = True,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Packed samples in occupied space: ray index (M,), t (M,), delta (M,), points (M, 3).

        With ``skip`` (bounded scenes, mostly empty occupancy) rays are first cut into segments of
        ``SEGMENT`` samples and a segment is only expanded where the occupancy, dilated to cover
        the whole segment, holds something at its midpoint; the samples are exactly those of
        ``skip=False`` (every sample is generated and tested), in the same order.
        """
        grid = self.grid
        step = grid.step_size
        device = origins.device
        if grid.contraction == "none":
            box = grid.occupied_box
            t_enter, t_exit = ray_aabb(origins, directions, box[0], box[1])  # t_enter ≥ 0; near is too
            lo = torch.maximum(near, t_enter)
            hi = torch.minimum(far, t_exit)
            jitter = self._jitter(origins, perturb, generator)
            # samples lo + (k + jitter) · step < hi, packed ray after ray without an (R, S) array
            counts = torch.ceil((hi - lo) / step - jitter).clamp_min(0).long()
            coarse = self._segment_occupancy() if skip else None
            if coarse is None:
                ray = torch.repeat_interleave(torch.arange(len(origins), device=device), counts)
                first = torch.cumsum(counts, 0) - counts
                k = torch.arange(len(ray), device=device) - first[ray]
            else:
                ray, k = self._occupied_segments(origins, directions, lo, jitter, counts, coarse)
            t = lo[ray] + (k.to(origins.dtype) + jitter[ray]) * step
            delta = torch.full_like(t, step)
        else:
            t2, delta2, valid = self._contracted_samples(origins, directions, near, far, perturb, generator)
            flat = valid.reshape(-1).nonzero().squeeze(1)
            ray = flat // t2.shape[1]
            t, delta = t2.reshape(-1)[flat], delta2.reshape(-1)[flat]
        points = torch.addcmul(origins[ray], directions[ray], t[:, None])
        keep = self._lookup(grid.occupancy, points).nonzero().squeeze(1)
        return ray[keep], t[keep], delta[keep], points[keep]

    def _lookup(self, occupancy: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
        """(M,) bool: ``occupancy`` (grid shape) at the grid point nearest each normalised-frame point (M, 3)."""
        grid = self.grid
        g = grid.to_grid(points)
        shape = grid.shape.to(points.device)
        cell = ((g - grid.box_min) / (grid.box_max - grid.box_min) * (shape - 1)).round().long()
        cell = torch.minimum(cell.clamp_min(0), shape - 1)
        flat_cell = (cell[:, 0] * shape[1] + cell[:, 1]) * shape[2] + cell[:, 2]
        return occupancy.reshape(-1)[flat_cell]

    def _segment_occupancy(self) -> torch.Tensor | None:
        """The occupancy dilated so that its value at a segment's midpoint covers all the segment's
        samples, or None when skipping would not pay (contracted scenes, occupancy mostly full).

        A segment's samples lie within h = (SEGMENT − 1)/2 · step_ratio grid spacings of its
        midpoint on every axis, so their nearest grid points differ from the midpoint's by at most
        ⌊h⌋ + 1: dilating by that many points is exact (conservative) for the midpoint test.
        """

        def dilate(occ: torch.Tensor) -> torch.Tensor | None:
            reach = int(math.floor((SEGMENT - 1) / 2 * self.config.step_ratio)) + 1
            if self.grid.contraction != "none" or float(occ.float().mean()) >= 0.5:
                return None
            return F.max_pool3d(occ[None, None].float(), kernel_size=2 * reach + 1, stride=1, padding=reach)[0, 0] > 0

        return self._from_occupancy("segments", dilate)

    def _from_occupancy(self, name: str, make: Any) -> Any:
        """``make(occupancy)``, kept under ``name`` until the occupancy changes (it is replaced, or changed in
        place)."""
        occ = self.grid.occupancy
        key = (id(occ), occ._version, tuple(occ.shape))
        cache = self.__dict__.setdefault("_occupancy_cache", {})
        if name not in cache or cache[name][0] != key:
            cache[name] = (key, make(occ))
        return cache[name][1]

    def _occupied_segments(
        self,
        origins: torch.Tensor,
        directions: torch.Tensor,
        lo: torch.Tensor,
        jitter: torch.Tensor,
        counts: torch.Tensor,
        coarse: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Ray index (M,) and sample number k (M,) of the samples in segments whose midpoint ``coarse`` marks."""
        device = origins.device
        step = self.grid.step_size
        n_seg = (counts + SEGMENT - 1) // SEGMENT
        seg_ray = torch.repeat_interleave(torch.arange(len(origins), device=device), n_seg)
        seg = torch.arange(len(seg_ray), device=device) - (torch.cumsum(n_seg, 0) - n_seg)[seg_ray]
        t_mid = lo[seg_ray] + (seg.to(origins.dtype) * SEGMENT + (SEGMENT - 1) / 2 + jitter[seg_ray]) * step
        mid = torch.addcmul(origins[seg_ray], directions[seg_ray], t_mid[:, None])
        kept = self._lookup(coarse, mid).nonzero().squeeze(1)
        seg_ray, seg = seg_ray[kept], seg[kept]
        n_in = torch.clamp(counts[seg_ray] - seg * SEGMENT, max=SEGMENT)
        owner = torch.repeat_interleave(torch.arange(len(seg_ray), device=device), n_in)
        within = torch.arange(len(owner), device=device) - (torch.cumsum(n_in, 0) - n_in)[owner]
        return seg_ray[owner], seg[owner] * SEGMENT + within

    def _contracted_samples(
        self,
        origins: torch.Tensor,
        directions: torch.Tensor,
        near: torch.Tensor,
        far: torch.Tensor,
        perturb: bool,
        generator: torch.Generator | None,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Samples spaced evenly in contracted space: uniform in t up to distance 1, then in 1/t."""
        step = self.grid.step_size
        n_inner = int(math.ceil(2.0 / step))
        n_outer = int(math.ceil(1.0 / step))
        s = torch.linspace(0.0, 1.0, n_inner + n_outer + 1, device=origins.device)
        split = n_inner / (n_inner + n_outer)
        far_c = far.clamp_min(near + 1e-6)
        inner_end = torch.minimum(near + 2.0, far_c)

        # piecewise map s ∈ [0, 1] → t: linear to inner_end, then linear in disparity to far
        def to_t(u: torch.Tensor) -> torch.Tensor:
            a = (u / split).clamp(max=1.0)
            b = ((u - split) / (1 - split)).clamp(min=0.0)
            t_in = near[:, None] + a * (inner_end - near)[:, None]
            inv = 1.0 / inner_end[:, None] * (1 - b) + 1.0 / far_c[:, None] * b
            return torch.where(u <= split, t_in, 1.0 / inv)

        if perturb:
            u = torch.rand(len(origins), len(s) - 1, generator=generator, device=origins.device)
        else:
            u = torch.full((len(origins), len(s) - 1), 0.5, device=origins.device)
        mids = s[None, :-1] + u * (s[1] - s[0])
        edges = to_t(s[None, :].expand(len(origins), -1))
        t = to_t(mids)
        delta = edges[:, 1:] - edges[:, :-1]
        valid = delta > 0
        return t, delta, valid

    def _pass_one(
        self, ray: torch.Tensor, t: torch.Tensor, delta: torch.Tensor, points: torch.Tensor, n_rays: int
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Pass 1 (no gradient, density only, one fused look-up) of marched samples (M,): the transmittance, to
        drop samples behind opaque surfaces (T ≤ ``termination``) and empty ones (σδ ≤ 1e-7); the survivors'
        ray (K,), t (K,), delta (K,), grid-frame points (K, 3) and density (K,)."""
        if not len(ray):
            empty = torch.zeros(0, device=points.device)
            return ray, t, delta, torch.zeros(0, 3, device=points.device), empty
        grid = self.grid
        with torch.no_grad():
            g = grid.to_grid(points)
            sigma = grid.sigma(grid.raw_density_sampled(g))
            optical = sigma * delta
            trans = packed.transmittance(optical, ray, n_rays)
            alive = ((trans > self.config.termination) & (optical > 1e-7)).nonzero().squeeze(1)
        return ray[alive], t[alive], delta[alive], g[alive], sigma[alive]

    def _jitter(self, origins: torch.Tensor, perturb: bool, generator: torch.Generator | None) -> torch.Tensor:
        """(R,) each ray's first sample offset, in steps: random in training (``perturb``), else 0.5."""
        if perturb:
            return torch.rand(len(origins), generator=generator, device=origins.device)
        return torch.full((len(origins),), 0.5, device=origins.device)

    # --------------------------------------------------------------------------- rendering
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
        """See ``RadianceModel.render_rays``; adds "n_samples" (samples evaluated) and, in training, "loss_tv"."""
        n_rays = len(origins)
        grid = self.grid
        if self._native_rendering(origins):
            return self._render_native(origins, directions, near, far, background)
        if self._native_march(origins):  # the march and pass 1 in C (the same samples survive)
            ray, t = grid_march.march_grid_rays(
                self._grid_arrays(), origins, directions, near, far, self._jitter(origins, perturb, generator)
            )
            delta = torch.full_like(t, grid.step_size)
            g = grid.to_grid(torch.addcmul(origins[ray], directions[ray], t[:, None]))
            first_sigma = None  # only rendering reuses it, and rendering has no gradient
        else:
            ray, t, delta, g, first_sigma = self._pass_one(
                *self._march(origins, directions, near, far, perturb, generator), n_rays
            )
        # pass 2 (with gradient) on the surviving samples; the total variation's grid pairs are looked
        # up in the same call, so the density grid gets one sparse gradient (adding two costs a sort)
        tv = self.training and self.config.tv_density > 0
        rendering = not torch.is_grad_enabled()
        if not rendering:
            index, weights = grid._corners(g)
        if tv:
            pairs, signs = grid.tv_pairs(
                generator if generator is not None and generator.device == origins.device else None
            )
            pad = index.shape[1] - 2  # zero-weight corners on a row the pair already touches
            lookup = grid._interp(
                grid.density_grid,
                torch.cat([index, torch.cat([pairs, pairs[:, :1].expand(-1, pad)], dim=1)]),
                torch.cat([weights, torch.cat([signs, signs.new_zeros(len(pairs), pad)], dim=1)]),
            )[:, 0]
            raw, differences = lookup[: len(index)], lookup[len(index) :]
            sigma = grid.sigma(raw)
        elif not rendering:
            sigma = grid.sigma(grid._interp(grid.density_grid, index, weights)[:, 0])
        else:  # rendering only: pass 1's densities are these (same grid, same points)
            sigma = first_sigma
        w, trans, optical = packed.compositing_weights(sigma, delta, ray, n_rays)
        acc = packed.sum_per_ray(w, ray, n_rays)
        if not rendering:
            rgb_samples = grid._colour(index, weights, directions[ray])
            rgb = packed.sum_per_ray(w[:, None] * rgb_samples, ray, n_rays)
        else:  # samples of negligible weight cannot change the colour (< 1e-4 · samples): no corners, no colour
            seen = (w > COLOUR_MIN_WEIGHT).nonzero().squeeze(1)
            rgb_samples = grid._colour(*grid._corners(g[seen]), directions[ray[seen]])
            rgb = packed.sum_per_ray(w[seen, None] * rgb_samples, ray[seen], n_rays)
        rgb = rgb + (1.0 - acc)[:, None] * background
        depth = packed.expected_depth(w, t, ray, acc, near, far)
        with torch.no_grad():
            cum = packed.inclusive_cumsum(w.detach(), ray, n_rays)
            median = packed.interpolated_median_depth(cum, trans.detach(), sigma.detach(), t, delta, ray, far)
        out = {
            "rgb": rgb,
            "accumulation": acc,
            "depth": depth,
            "depth_median": median,
            "n_samples": torch.tensor(float(len(ray))),
        }
        if not self.training:  # rendering for export and evaluation: the training step has no use for it
            with torch.no_grad():
                out["depth_spread"] = packed.depth_spread(cum, acc, t, ray, far)
        self.last_samples_per_ray = len(ray) / max(n_rays, 1)  # diagnostics (benchmarks)
        if self.training and self.config.sparsity > 0 and len(optical):
            out["loss_sparsity"] = self.config.sparsity * (
                optical.sum() / n_rays if self.config.sparsity_mean == "ray" else optical.mean()
            )
        if tv:
            out["loss_tv"] = self.config.tv_density * (differences**2).mean() * 3.0
        if (
            self.training
            and self.config.distortion > 0
            and len(w)
            and self.current_step >= self.config.distortion_start
        ):
            out["loss_distortion"] = self.config.distortion * packed.distortion_loss(w, t, delta, ray, n_rays)
        return out

    def _native(self, origins: torch.Tensor) -> bool:
        """Whether the C kernels can take these rays: a bounded grid on the CPU, the kernels built
        (``NERFTWIN_NATIVE=0`` keeps the PyTorch code)."""
        return self.grid.contraction == "none" and origins.device.type == "cpu" and grid_march.available()

    def _native_rendering(self, origins: torch.Tensor) -> bool:
        """Whether ``render_rays`` renders in C: rendering (eval mode, no gradient) where ``_native``."""
        return not self.training and not torch.is_grad_enabled() and self._native(origins)

    def _native_march(self, origins: torch.Tensor) -> bool:
        """Whether ``render_rays`` marches in C (``render.grid_march.march_grid_rays``): a step with gradient
        where ``_native``."""
        return torch.is_grad_enabled() and self._native(origins)

    def _grid_arrays(self) -> grid_march.GridArrays:
        """The grid as ``render.grid_march`` reads it."""
        grid = self.grid
        return grid_march.GridArrays(
            density=grid.density_grid.detach()[:, 0],
            colour=grid.colour_grid.detach(),
            n_sh=grid.n_sh,
            occupancy=grid.occupancy,
            blocks=self._block_occupancy(),
            box_min=grid.box_min,
            box_max=grid.box_max,
            occupied_box=grid.occupied_box,
            step=grid.step_size,
            shift=grid._shift(),
            unit=grid._unit(),
            termination=self.config.termination,
            colour_min_weight=COLOUR_MIN_WEIGHT,
        )

    def _block_occupancy(self) -> torch.Tensor:
        """``grid_march.block_occupancy`` of the occupancy, kept until the occupancy changes."""
        return self._from_occupancy("blocks", grid_march.block_occupancy)

    def _render_native(
        self, origins: torch.Tensor, directions: torch.Tensor, near: torch.Tensor, far: torch.Tensor, background: Any
    ) -> dict[str, torch.Tensor]:
        """``render_rays`` without gradient by ``render.grid_march`` (the same outputs)."""
        out = grid_march.render_grid_rays(
            self._grid_arrays(), origins, directions, near, far, torch.as_tensor(background).expand(len(origins), 3)
        )
        samples = out.pop("samples")
        out["n_samples"] = torch.tensor(float(samples.sum()))
        self.last_samples_per_ray = float(samples.sum()) / max(len(origins), 1)
        return out
