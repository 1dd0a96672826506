"""Grid look-ups whose gradients touch only the rows a batch used, and the Adam that updates only those.

``gather_trilinear(table, index, weights)`` interpolates rows of a (V, C) table; its backward pass
returns an *uncoalesced* sparse gradient (the 8·N rows looked up, no sorting). ``LazyAdam`` sums
such gradients into a dense scratch buffer, finds the touched rows with a boolean mask (no sort)
and applies the Adam update to those rows only, with the global step's bias correction — on rows
that are touched every step it equals ``torch.optim.Adam``. Reference: ``gather_trilinear_reference``
(plain indexing, dense autograd) and ``torch.optim.Adam``; tests check that they agree. On the CPU the
gather's forward pass and the sparse step run in the C kernels of ``sparse_grid.c`` (the same sums and
update, in threads), whose reference and fallback are the PyTorch code here.
"""

from __future__ import annotations

import ctypes
from pathlib import Path
from typing import Any

import torch

from nerftwin.render import native

KERNEL = Path(__file__).with_suffix(".c")
"""The C kernels of the gather's forward pass and of LazyAdam's sparse step (CPU, float32)."""


class _GatherTrilinear(torch.autograd.Function):
    @staticmethod
    def forward(ctx: Any, table: torch.Tensor, index: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:  # noqa: D102
        ctx.save_for_backward(index, weights)
        ctx.table_shape = table.shape
        return _weighted_rows(table, index, weights)

    @staticmethod
    def backward(ctx: Any, grad_out: torch.Tensor) -> tuple[torch.Tensor | None, None, None]:  # noqa: D102
        index, weights = ctx.saved_tensors
        if not ctx.needs_input_grad[0]:
            return None, None, None
        values = (weights[:, :, None] * grad_out[:, None, :]).reshape(-1, grad_out.shape[1])
        grad = torch.sparse_coo_tensor(
            index.reshape(1, -1), values, ctx.table_shape, is_coalesced=False, check_invariants=False
        )
        return grad, None, None


def gather_trilinear(table: torch.Tensor, index: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """Σ_k weights[n, k] · table[index[n, k]].

    Args:
        table: (V, C) values (a parameter; its gradient comes back sparse).
        index: (N, K) row indices (K = 8 corners for trilinear interpolation).
        weights: (N, K) interpolation weights (no gradient is returned for them).

    Returns:
        (N, C).
    """
    if not table.requires_grad or not torch.is_grad_enabled():
        return _weighted_rows(table, index, weights)
    return _GatherTrilinear.apply(table, index, weights)


def _weighted_rows(table: torch.Tensor, index: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """Σ_k w[n, k] · table[index[n, k]]: by ``sparse_grid.c`` on the CPU, else with one ``index_select`` (much faster
    than advanced indexing) and a batched product."""
    out = _weighted_rows_native(table, index, weights)
    if out is not None:
        return out
    return _weighted_rows_torch(table, index, weights)


def _weighted_rows_native(table: torch.Tensor, index: torch.Tensor, weights: torch.Tensor) -> torch.Tensor | None:
    """``_weighted_rows`` by the C kernel; None where it cannot take the arguments: not float32 on the CPU, a
    gradient to carry (the kernel makes none), or the kernel not built."""
    tensors = (table, index, weights)
    if any(t.device.type != "cpu" for t in tensors) or table.dtype != torch.float32 or table.dim() != 2:
        return None
    if torch.is_grad_enabled() and (table.requires_grad or weights.requires_grad):
        return None
    library = _library()
    if library is None:
        return None
    table = table.detach().contiguous()
    index = index.to(torch.int64).contiguous()
    weights = weights.detach().to(torch.float32).contiguous()
    out = torch.empty(index.shape[0], table.shape[1], dtype=torch.float32)
    status = library.nerftwin_gather(
        table.shape[0],
        table.shape[1],
        table.data_ptr(),
        index.shape[0],
        index.shape[1],
        index.data_ptr(),
        weights.data_ptr(),
        out.data_ptr(),
        torch.get_num_threads(),
    )
    if status != 0:
        raise IndexError(f"a grid index outside the table of {table.shape[0]} rows")
    return out


def _weighted_rows_torch(table: torch.Tensor, index: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """``_weighted_rows`` in PyTorch: the kernel's reference and fallback."""
    n, k = index.shape
    rows = torch.index_select(table, 0, index.reshape(-1)).view(n, k, table.shape[1])
    return torch.bmm(weights.view(n, 1, k), rows).view(n, table.shape[1])


def gather_trilinear_reference(table: torch.Tensor, index: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """The same with plain indexing (dense gradient) — the slow, obvious reference."""
    return (table[index] * weights[:, :, None]).sum(dim=1)


class LazyAdam(torch.optim.Optimizer):
    """Adam for (V, C) tables with sparse, uncoalesced gradients; updates only the touched rows.

    Args:
        params: parameter groups (each parameter a 2-D table); groups may set ``lr``.
        betas, eps: as ``torch.optim.Adam``.
    """

    def __init__(
        self, params: Any, lr: float = 1e-2, betas: tuple[float, float] = (0.9, 0.99), eps: float = 1e-15
    ) -> None:
        super().__init__(params, {"lr": lr, "betas": betas, "eps": eps})

    @torch.no_grad()
    def step(self, closure: Any = None) -> None:  # type: ignore[override]
        for group in self.param_groups:
            beta1, beta2 = group["betas"]
            for p in group["params"]:
                if p.grad is None:
                    continue
                state = self.state[p]
                if not state:
                    state["step"] = torch.zeros((), dtype=torch.float64)
                    state["exp_avg"] = torch.zeros_like(p)
                    state["exp_avg_sq"] = torch.zeros_like(p)
                state["step"] += 1
                step = float(state["step"])
                grad = p.grad
                if grad.is_sparse and _adam_step_native(p, grad, state, group, step):
                    continue
                if grad.is_sparse:
                    dense = state.pop("scratch") if "scratch" in state else torch.zeros_like(p)
                    rows_grad = grad._indices()[0]
                    dense.index_put_((rows_grad,), grad._values(), accumulate=True)  # faster than index_add_
                    touched = torch.zeros(p.shape[0], dtype=torch.bool, device=p.device)
                    touched[rows_grad] = True
                    rows = touched.nonzero().squeeze(1)
                    g = dense.index_select(0, rows)
                    dense.index_fill_(0, rows, 0.0)
                    state["scratch"] = dense  # kept all-zero for the next step (not checkpointed)
                else:
                    rows = torch.arange(p.shape[0], device=p.device)
                    g = grad
                # index_select / index_copy_ rather than advanced indexing: the same values, a fraction of the time
                m = state["exp_avg"].index_select(0, rows).mul_(beta1).add_(g, alpha=1 - beta1)
                v = state["exp_avg_sq"].index_select(0, rows).mul_(beta2).addcmul_(g, g, value=1 - beta2)
                state["exp_avg"].index_copy_(0, rows, m)
                state["exp_avg_sq"].index_copy_(0, rows, v)
                bias1 = 1 - beta1**step
                bias2 = 1 - beta2**step
                update = m.div(bias1).div_(v.div(bias2).sqrt_().add_(group["eps"]))
                p.index_copy_(0, rows, p.index_select(0, rows).add_(update, alpha=-group["lr"]))

    def state_dict(self) -> dict[str, Any]:  # the scratch buffers are always zero: do not save them
        state = super().state_dict()
        for entry in state["state"].values():
            entry.pop("scratch", None)
            entry.pop("touched", None)
        return state


def _library() -> ctypes.CDLL | None:
    library = native.load(KERNEL)
    if library is not None and not getattr(library, "_nerftwin_typed", False):
        pointer, i64, f32 = ctypes.c_void_p, ctypes.c_int64, ctypes.c_float
        function = library.nerftwin_lazy_adam
        function.argtypes = [i64, i64, *[pointer] * 5, i64, pointer, pointer, *[f32] * 6, ctypes.c_int]
        function.restype = ctypes.c_int
        library.nerftwin_gather.argtypes = [i64, i64, pointer, i64, i64, pointer, pointer, pointer, ctypes.c_int]
        library.nerftwin_gather.restype = ctypes.c_int
        library._nerftwin_typed = True
    return library


def _adam_step_native(p: torch.Tensor, grad: torch.Tensor, state: dict[str, Any], group: dict, step: float) -> bool:
    """LazyAdam's sparse step on ``p`` (V, C) by ``sparse_grid.c``; False (nothing done) where the kernel cannot
    take it: not on the CPU, not float32, or the kernel not built."""
    if p.device.type != "cpu" or p.dtype != torch.float32 or p.dim() != 2 or not p.is_contiguous():
        return False
    library = _library()
    if library is None:
        return False
    if "scratch" not in state:
        state["scratch"] = torch.zeros_like(p)
    if "touched" not in state:
        state["touched"] = torch.zeros(p.shape[0], dtype=torch.uint8)
    rows = grad._indices()[0].contiguous()
    values = grad._values().to(torch.float32).contiguous()
    beta1, beta2 = group["betas"]
    buffers = (p, state["exp_avg"], state["exp_avg_sq"], state["scratch"], state["touched"])
    if not all(b.is_contiguous() for b in buffers):
        return False
    status = library.nerftwin_lazy_adam(
        p.shape[0],
        p.shape[1],
        *(b.data_ptr() for b in buffers),
        len(rows),
        rows.data_ptr(),
        values.data_ptr(),
        group["lr"],
        beta1,
        beta2,
        group["eps"],
        1 - beta1**step,
        1 - beta2**step,
        torch.get_num_threads(),
    )
    if status != 0:
        raise ValueError(f"LazyAdam: a sparse gradient row outside the table of {p.shape[0]} rows")
    return True


_CORNERS = torch.tensor([[dx, dy, dz] for dx in (0, 1) for dy in (0, 1) for dz in (0, 1)])
"""(8, 3) the cell corners' offsets, x slowest: the order of ``trilinear_lookup``'s columns."""


def grid_shape(size: torch.Tensor, resolution: int, minimum: int = 2) -> tuple[int, int, int]:
    """Grid points per axis for a box of ``size`` (3,) with ``resolution`` points along its longest side
    (at least ``minimum`` per axis)."""
    spacing = float(size.max()) / (resolution - 1)
    return tuple(max(minimum, int(round(float(s) / spacing)) + 1) for s in size)  # type: ignore[return-value]


def trilinear_lookup(u: torch.Tensor, shape: tuple[int, int, int]) -> tuple[torch.Tensor, torch.Tensor]:
    """Flat corner indices (N, 8) and weights (N, 8) of continuous grid coordinates u (N, 3) ∈ [0, shape − 1].

    The cell's first corner plus each corner's flat offset, and the weights as the outer product of the three
    axes' (1 − f, f): no (N, 8, 3) array (``trilinear_lookup_reference`` builds one; the results are equal).
    """
    dims = torch.tensor(shape, device=u.device)
    u = torch.minimum(u.clamp_min(0.0), (dims - 1).to(u.dtype))
    base = torch.minimum(u.floor().long(), dims - 2)
    frac = u - base
    first = (base[:, 0] * shape[1] + base[:, 1]) * shape[2] + base[:, 2]
    offsets = (_CORNERS[:, 0] * shape[1] + _CORNERS[:, 1]) * shape[2] + _CORNERS[:, 2]
    index = first[:, None] + offsets.to(u.device)
    axis = torch.stack([1.0 - frac, frac], dim=2)  # (N, 3, 2): each axis's weight of its low and high corner
    weights = axis[:, 0, :, None, None] * axis[:, 1, None, :, None] * axis[:, 2, None, None, :]
    return index, weights.reshape(-1, 8)


def trilinear_lookup_reference(u: torch.Tensor, shape: tuple[int, int, int]) -> tuple[torch.Tensor, torch.Tensor]:
    """``trilinear_lookup`` the obvious way: every corner's (x, y, z) cell, the weights as a product over axes."""
    dims = torch.tensor(shape, device=u.device)
    u = torch.minimum(u.clamp_min(0.0), (dims - 1).to(u.dtype))
    base = torch.minimum(u.floor().long(), dims - 2)
    frac = u - base
    corners = _CORNERS.to(u.device)
    cell = base[:, None, :] + corners[None, :, :]  # (N, 8, 3)
    index = (cell[..., 0] * shape[1] + cell[..., 1]) * shape[2] + cell[..., 2]
    weights = torch.where(corners[None].bool(), frac[:, None, :], 1.0 - frac[:, None, :]).prod(dim=-1)
    return index, weights
