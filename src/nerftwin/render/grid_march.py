"""Rendering a bounded density + SH-colour grid along rays with the C kernel ``grid_march.c`` (no gradient).

``render_grid_rays`` gives the outputs of the fast field's PyTorch rendering path (``FastModel.render_rays``
without gradient, no contraction), which is its reference, with the same samples, but marches each ray only
as far as its transmittance is above the termination and needs no packed (M,) arrays: a 1080×1920 fox view
takes seconds where the PyTorch path takes over a minute on 2 cores. ``march_grid_rays`` gives a training
step's samples: those the PyTorch march and its no-gradient density pass keep.
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass
from pathlib import Path

import torch

from nerftwin.render import native
from nerftwin.render.samplers import ray_aabb

KERNEL = Path(__file__).with_suffix(".c")
BLOCK = 4
"""Grid points per side of the blocks whose emptiness lets a ray stride across them."""


@dataclass
class GridArrays:
    """The grid as the kernel reads it (CPU, contiguous).

    Attributes:
        density: (V,) float32 raw density; colour: (V, 3 · n_sh) float32 SH coefficients (colour-major);
        occupancy: (X, Y, Z) bool, V = X·Y·Z, x slowest; blocks: ``block_occupancy(occupancy)``;
        box_min, box_max: (3,) the grid's box;
        occupied_box: (2, 3) the box rays are marched through; step: sample spacing; shift, unit: σ =
        softplus(raw + shift) · unit; termination: transmittance below which a ray stops;
        colour_min_weight: samples of smaller weight skip the colour look-up.
    """

    density: torch.Tensor
    colour: torch.Tensor
    n_sh: int
    occupancy: torch.Tensor
    blocks: torch.Tensor
    box_min: torch.Tensor
    box_max: torch.Tensor
    occupied_box: torch.Tensor
    step: float
    shift: float
    unit: float
    termination: float
    colour_min_weight: float


def block_occupancy(occupancy: torch.Tensor, block: int = BLOCK) -> torch.Tensor:
    """(⌈X/block⌉, ⌈Y/block⌉, ⌈Z/block⌉) bool: whether any grid point of each block of ``occupancy`` (X, Y, Z)
    is occupied (blocks at the far faces hold fewer points)."""
    sizes = [-(-int(n) // block) for n in occupancy.shape]
    padded = torch.zeros([n * block for n in sizes], dtype=torch.bool, device=occupancy.device)
    padded[: occupancy.shape[0], : occupancy.shape[1], : occupancy.shape[2]] = occupancy
    return padded.view(sizes[0], block, sizes[1], block, sizes[2], block).any(dim=5).any(dim=3).any(dim=1)


def available() -> bool:
    """True when the kernel is built and loaded (``native.unavailable_reason(KERNEL)`` says why not)."""
    return _library() is not None


def _library() -> ctypes.CDLL | None:
    library = native.load(KERNEL)
    if library is not None and not getattr(library, "_nerftwin_typed", False):
        function = library.nerftwin_render_grid
        pointer, i64, f32 = ctypes.c_void_p, ctypes.c_int64, ctypes.c_float
        rays, grids, boxes, outputs = [pointer] * 5, [pointer] * 2, [pointer] * 3, [pointer] * 6
        # n_rays, rays, grids, n_sh, occupancy, shape, blocks, block, boxes, 5 numbers, outputs, threads
        function.argtypes = [i64, *rays, *grids, ctypes.c_int, pointer, pointer, pointer, i64, *boxes, *[f32] * 5]
        function.argtypes += [*outputs, ctypes.c_int]
        function.restype = ctypes.c_int
        march = library.nerftwin_march_grid
        # n_rays, origins, directions, near, far, jitter, density, occupancy, shape, blocks, block, boxes, 4 numbers,
        # offsets, t_out, kept, threads
        march.argtypes = [i64, *[pointer] * 5, pointer, pointer, pointer, pointer, i64, *boxes, *[f32] * 4]
        march.argtypes += [pointer, pointer, pointer, ctypes.c_int]
        march.restype = ctypes.c_int
        library._nerftwin_typed = True
    return library


def render_grid_rays(
    grid: GridArrays,
    origins: torch.Tensor,
    directions: torch.Tensor,
    near: torch.Tensor,
    far: torch.Tensor,
    background: torch.Tensor,
    threads: int | None = None,
) -> dict[str, torch.Tensor]:
    """Render rays through ``grid``.

    Args:
        origins, directions: (R, 3) grid-frame rays, unit directions; near, far: (R,); background: (R, 3).
        threads: worker threads (default: ``torch.get_num_threads()``).

    Returns:
        "rgb" (R, 3), "accumulation", "depth", "depth_median", "depth_spread" (R,), "samples" (R,) int64: the
        samples composited per ray.

    Raises:
        RuntimeError: the kernel is not available, or it ran out of memory.
    """
    library = _required_library()
    n = len(origins)
    rays = [_cpu(t) for t in (origins, directions, near, far, background)]
    arrays = _grid_tensors(grid)
    out = {k: torch.empty(n, dtype=torch.float32) for k in ("accumulation", "depth", "depth_median", "depth_spread")}
    out["rgb"] = torch.empty(n, 3, dtype=torch.float32)
    out["samples"] = torch.empty(n, dtype=torch.int64)
    status = library.nerftwin_render_grid(
        n,
        *(t.data_ptr() for t in rays),
        arrays["density"].data_ptr(),
        arrays["colour"].data_ptr(),
        grid.n_sh,
        *_grid_arguments(grid, arrays),
        grid.colour_min_weight,
        *(out[k].data_ptr() for k in ("rgb", "accumulation", "depth", "depth_median", "depth_spread", "samples")),
        int(threads or torch.get_num_threads()),
    )
    _check(status)
    return out


def march_grid_rays(
    grid: GridArrays,
    origins: torch.Tensor,
    directions: torch.Tensor,
    near: torch.Tensor,
    far: torch.Tensor,
    jitter: torch.Tensor,
    threads: int | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The samples a training step evaluates: ``lo + (k + jitter) · step`` from each ray's entry into the occupied
    box, where the nearest grid point is occupied, before the transmittance falls to the termination, of optical
    depth above 1e-7 (``FastModel``'s march and pass 1).

    Args:
        origins, directions: (R, 3) grid-frame rays, unit directions; near, far, jitter: (R,).

    Returns:
        ray (M,) int64 and t (M,) float32, ray after ray, t increasing within a ray.
    """
    library = _required_library()
    flat = [_cpu(t) for t in (origins, directions, near, far, jitter)]
    box = grid.occupied_box.detach().cpu().float()
    t_enter, t_exit = ray_aabb(flat[0], flat[1], box[0], box[1])
    lo, hi = torch.maximum(flat[2], t_enter), torch.minimum(flat[3], t_exit)
    counts = torch.ceil((hi - lo) / grid.step - flat[4]).clamp_min(0).long()  # room for each ray's samples
    offsets = torch.zeros(len(counts) + 1, dtype=torch.int64)
    torch.cumsum(counts, 0, out=offsets[1:])
    t_out = torch.empty(int(offsets[-1]), dtype=torch.float32)
    kept = torch.empty(len(counts), dtype=torch.int64)
    arrays = _grid_tensors(grid)
    status = library.nerftwin_march_grid(
        len(counts),
        *(t.data_ptr() for t in flat),
        arrays["density"].data_ptr(),
        *_grid_arguments(grid, arrays),
        offsets.data_ptr(),
        t_out.data_ptr(),
        kept.data_ptr(),
        int(threads or torch.get_num_threads()),
    )
    _check(status)
    ray = torch.repeat_interleave(torch.arange(len(counts)), kept)
    within = torch.arange(len(ray)) - (torch.cumsum(kept, 0) - kept)[ray]
    device = origins.device
    return ray.to(device), t_out[offsets[:-1][ray] + within].to(device)


def _required_library() -> ctypes.CDLL:
    """The loaded kernel; RuntimeError (saying why) where it is not available."""
    library = _library()
    if library is None:
        raise RuntimeError(f"the grid kernel is not available: {native.unavailable_reason(KERNEL)}")
    return library


def _cpu(t: torch.Tensor) -> torch.Tensor:
    """``t`` as a contiguous float32 CPU tensor (no copy where it is one)."""
    return t.detach().to("cpu", torch.float32).contiguous()


def _grid_tensors(grid: GridArrays) -> dict[str, object]:
    """The grid's arrays as the kernel reads them: "density", "colour", "occupancy" (bool), "shape" (3,) int64,
    "blocks" (bool) and "boxes" [box_min, box_max, occupied_box]; checked against each other."""
    occupancy = grid.occupancy.detach().cpu().contiguous()  # bool: one byte of 0 or 1 a point
    if occupancy.dtype != torch.bool:
        occupancy = occupancy.bool().contiguous()
    shape = torch.tensor(occupancy.shape, dtype=torch.int64)
    points = int(shape.prod())
    if grid.density.numel() != points or grid.colour.numel() != points * 3 * grid.n_sh:
        raise ValueError("the density, colour and occupancy grids must have the same number of points")
    blocks = grid.blocks.detach().cpu().contiguous()
    if tuple(blocks.shape) != tuple(-(-int(side) // BLOCK) for side in shape) or blocks.dtype != torch.bool:
        raise ValueError(f"blocks must be block_occupancy(occupancy) with blocks of {BLOCK}")
    return {
        "density": _cpu(grid.density),
        "colour": _cpu(grid.colour),
        "occupancy": occupancy,
        "shape": shape,
        "blocks": blocks,
        "boxes": [_cpu(b) for b in (grid.box_min, grid.box_max, grid.occupied_box)],
    }


def _grid_arguments(grid: GridArrays, arrays: dict[str, object]) -> list:
    """The kernels' shared arguments: occupancy, shape, blocks, block, the three boxes, step, shift, unit and
    termination."""
    pointers = [arrays[k].data_ptr() for k in ("occupancy", "shape", "blocks")]  # type: ignore[attr-defined]
    boxes = [b.data_ptr() for b in arrays["boxes"]]  # type: ignore[attr-defined]
    return [*pointers, BLOCK, *boxes, grid.step, grid.shift, grid.unit, grid.termination]


def _check(status: int) -> None:
    """Raise for a kernel's status: 1 out of memory, 2 bad arguments."""
    if status == 1:
        raise RuntimeError("the grid kernel ran out of memory")
    if status != 0:
        raise ValueError(f"the grid kernel refused its arguments (status {status})")
