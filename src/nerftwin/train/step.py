"""One optimisation step of a radiance field on a batch of rays, shared by the trainer and the coarse pass."""

from __future__ import annotations

import torch

from nerftwin.render.frame import SceneFrame
from nerftwin.render.volume import background_colours
from nerftwin.train.config import DEFAULT_LR
from nerftwin.train.distributed import SINGLE, DistContext
from nerftwin.train.losses import radiance_loss
from nerftwin.train.rays import RayPool

__all__ = ["DEFAULT_LR", "backdrop_colour", "border_colour", "train_step"]


BORDER_SAMPLES = 1 << 20
"""At most this many border pixels (evenly spread through the pool) give the border colour's median."""


def _border_pixels(pool: RayPool, samples: int) -> torch.Tensor:
    """(K, 3) colours of at most ``samples`` pixels near the images' border (``centrality`` ≥ 0.9), evenly spread."""
    ring = pool.where_centrality(0.9, float("inf"))
    if len(ring) == 0:
        ring = torch.arange(len(pool), device=pool.device)
    ring = ring[:: max(1, len(ring) // samples)]
    return pool.target(ring, pool.dataset_background.expand(len(ring), 3))


def border_colour(pool: RayPool) -> torch.Tensor:
    """(3,) per-channel median colour of the pixels near the images' border (``centrality`` ≥ 0.9):
    the first guess of a learned background (white for an object on a white backdrop)."""
    return _border_pixels(pool, BORDER_SAMPLES).median(dim=0).values


BACKDROP_SAMPLES = 20_000
"""Border pixels the backdrop colour is picked among."""
BACKDROP_CANDIDATES = 512
"""Colours among them tried as the backdrop's."""
BACKDROP_TOLERANCE = 0.01
"""A border pixel shows the backdrop when each channel lies within this of its colour: a flat sky or screen
does, a textured floor's pixels spread wider."""


def backdrop_colour(pool: RayPool) -> torch.Tensor:
    """(3,) the colour shared, within ``BACKDROP_TOLERANCE``, by the most pixels near the images' border: the
    flat sky above a tabletop's textured floor, where the median is the floor's (the floor fills more of the
    border). The median colour of those pixels."""
    colours = _border_pixels(pool, BACKDROP_SAMPLES)
    candidates = colours[:: max(1, len(colours) // BACKDROP_CANDIDATES)]
    counts = torch.cat(
        [
            ((colours[None, :, :] - chunk[:, None, :]).abs().amax(dim=2) <= BACKDROP_TOLERANCE).sum(dim=1)
            for chunk in candidates.split(64)
        ]
    )
    best = candidates[int(counts.argmax())]
    return colours[(colours - best).abs().amax(dim=1) <= BACKDROP_TOLERANCE].median(dim=0).values


def train_step(
    model: torch.nn.Module,
    optimizer: torch.optim.Optimizer,
    pool: RayPool,
    candidates: torch.Tensor | None,
    batch_size: int,
    background_kind: str,
    frame: SceneFrame,
    batch_gen: torch.Generator,
    sample_gen: torch.Generator,
    device: torch.device,
    ctx: DistContext = SINGLE,
) -> tuple[torch.Tensor, dict[str, float]]:
    """One optimisation step on a random batch of rays (drawn from ``candidates`` when given).

    In a distributed run this rank draws its share of the batch and the gradients are all-reduced.
    """
    n_local = ctx.local_batch(batch_size)
    if candidates is None:
        index = torch.randint(len(pool), (n_local,), generator=batch_gen).to(device)
    else:
        index = candidates[torch.randint(len(candidates), (n_local,), generator=batch_gen).to(device)]
    n = len(index)
    learned = model.learned_background() if background_kind == "learned" else None
    background = background_colours(background_kind, n, device, sample_gen, learned)
    # a learned background is the model's business: the target keeps the images' own background
    behind = pool.dataset_background.expand(n, 3) if background_kind == "learned" else background
    target = pool.target(index, behind)
    outputs = model.render_rays(
        *pool.rays(index),
        background,
        spacing=frame.spacing,
        perturb=True,
        generator=sample_gen,
    )
    loss, terms = radiance_loss(outputs, target)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    ctx.reduce_gradients(model, n_local / batch_size)
    optimizer.step()
    return loss.detach(), terms
