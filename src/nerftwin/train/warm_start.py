"""The fine grid starts from the coarse pass's field (DVGO's coarse-to-fine): the steps spent finding the scene
are not lost. Every fine grid point takes the coarse field's density and colour at its world position.

Bounded frames differ by a scale and a shift only (``render.frame.make_frame``), so directions, and the SH
coefficients that depend on them, are the same in both; a density per unit length scales with the frames'
units: σ_fine = σ_coarse · scale_coarse / scale_fine.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from nerftwin.render.frame import SceneFrame


def can_warm_start(model: Any, frame: SceneFrame, coarse_model: Any, coarse_frame: SceneFrame) -> bool:
    """True when both are grid fields over a bounded (uncontracted, non-NDC) frame."""
    grids = all(hasattr(m, "grid") and hasattr(m.grid, "assign") for m in (model, coarse_model))
    bounded = all(f.contraction == "none" and not f.is_ndc for f in (frame, coarse_frame))
    return grids and bounded


@torch.no_grad()
def warm_start(model: Any, frame: SceneFrame, coarse_model: Any, coarse_frame: SceneFrame) -> None:
    """Set ``model``'s grids (a ``FastModel`` over ``frame``) from ``coarse_model``'s field over ``coarse_frame``:
    density and colour at each grid point's world position (clamped to the coarse box), no density below the level
    the fine model's own clearing of empty space leaves (``FastField.empty_sigma``, so emptied space can fill
    again). Its occupancy is left full, to be refreshed on its own schedule: the coarse field's surfaces are
    soft slabs, which a threshold per (shorter) fine step would cut."""
    if not can_warm_start(model, frame, coarse_model, coarse_frame):
        raise ValueError("a warm start needs two grid fields over bounded frames")
    fine, coarse = model.grid, coarse_model.grid
    points = fine.grid_points().cpu().numpy().astype(np.float64)
    in_coarse = coarse_frame.points_to_model(frame.points_to_world(points))
    g = torch.as_tensor(in_coarse, dtype=torch.float32, device=coarse.density_grid.device)
    sigma, coeffs = coarse.values_at(g)
    sigma = sigma * (coarse_frame.scale / frame.scale)
    device = fine.density_grid.device
    fine.assign(sigma.to(device), coeffs.to(device), fine.empty_sigma())
