"""Grid look-ups whose gradients touch only the rows a batch used, and the Adam that updates only those.

``gather_trilinear(table, index, weights)`` interpolates rows of a (V, C) table; its backward pass
returns an *uncoalesced* sparse gradient (the 8·N rows looked up, no sorting). ``LazyAdam`` sums
such gradients into a dense scratch buffer, finds the touched rows with a boolean mask (no sort)
and applies the Adam update to those rows only, with the global step's bias correction — on rows
that are touched every step it equals ``torch.optim.Adam``. Reference: ``gather_trilinear_reference``
(plain indexing, dense autograd) and ``torch.optim.Adam``; tests check that they agree.
"""

from __future__ import annotations

from typing import Any

import torch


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
    """Σ_k w[n, k] · table[index[n, k]] with one ``index_select`` (much faster than advanced indexing)."""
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

    def state_dict(self) -> dict[str, Any]:  # the scratch buffer is always zero: do not save it
        state = super().state_dict()
        for entry in state["state"].values():
            entry.pop("scratch", None)
        return state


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
