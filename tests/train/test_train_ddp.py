"""Data-parallel training (torch.distributed, gloo on the CPU): gradients, loss curve, one checkpoint, resume."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
import torch

from nerftwin.field.fast import FastConfig, FastModel
from nerftwin.scene.dataset import load_dataset
from nerftwin.synthetic import write_synthetic
from nerftwin.train import distributed
from nerftwin.train.distributed import DistContext
from nerftwin.train.losses import radiance_loss
from nerftwin.train.trainer import TrainConfig, train

pytestmark = [
    pytest.mark.skipif(
        not torch.distributed.is_available() or not torch.distributed.is_gloo_available(),
        reason="torch built without gloo",
    ),
    pytest.mark.usefixtures("one_thread"),
]

TOTAL = 63  # rays in the gradient test's batch: 32 on rank 0, 31 on rank 1 (an uneven split)
OPTIONS = {"resolution_start": 16, "resolution": 24, "upsample_steps": "12"}
STEPS = 40


# ------------------------------------------------------------------------------------ units
def test_batch_shares_and_seeds():
    shares = [DistContext(rank=r, world_size=3).local_batch(100) for r in range(3)]
    assert shares == [34, 33, 33] and sum(shares) == 100
    assert DistContext().rank_seed(7) == 7  # rank 0 of a fresh run: the single-process seed
    seeds = {DistContext(rank=r, world_size=4).rank_seed(7) for r in range(4)}
    assert len(seeds) == 4
    with pytest.raises(Exception, match="batch size 1"):
        DistContext(rank=0, world_size=2).local_batch(1)


def _setup() -> tuple[FastModel, dict[str, torch.Tensor]]:
    """A small fast model with random grids and a fixed batch of rays through its box (same in every process)."""
    torch.manual_seed(0)
    model = FastModel(FastConfig(resolution_start=12, resolution=12, upsample_steps=(), tv_density=0.0, sparsity=0.0))
    model.set_box(torch.full((3,), -1.0), torch.full((3,), 1.0))
    with torch.no_grad():
        model.grid.density_grid.normal_(0.0, 2.0)
        model.grid.colour_grid.normal_(0.0, 1.0)
    gen = torch.Generator().manual_seed(1)
    origins = torch.randn(TOTAL, 3, generator=gen) * 0.2 + torch.tensor([0.0, 0.0, 3.0])
    target_points = torch.rand(TOTAL, 3, generator=gen) * 1.2 - 0.6
    directions = torch.nn.functional.normalize(target_points - origins, dim=1)
    rays = {
        "o": origins,
        "d": directions,
        "near": torch.full((TOTAL,), 1.0),
        "far": torch.full((TOTAL,), 5.0),
        "bg": torch.ones(TOTAL, 3),
        "target": torch.rand(TOTAL, 3, generator=gen),
    }
    return model, rays


def _loss(model: FastModel, rays: dict[str, torch.Tensor], sl: slice) -> torch.Tensor:
    out = model.render_rays(
        rays["o"][sl], rays["d"][sl], rays["near"][sl], rays["far"][sl], rays["bg"][sl], perturb=False
    )
    return radiance_loss(out, rays["target"][sl])[0]


def _dense(grad: torch.Tensor) -> torch.Tensor:
    return grad.coalesce().to_dense() if grad.is_sparse else grad


def _grad_worker(folder: str) -> None:
    ctx = distributed.context_from_env("cpu")
    model, rays = _setup()
    model.train()
    n = ctx.local_batch(TOTAL)
    start = sum(DistContext(rank=r, world_size=ctx.world_size).local_batch(TOTAL) for r in range(ctx.rank))
    _loss(model, rays, slice(start, start + n)).backward()
    ctx.reduce_gradients(model, n / TOTAL)
    grids = {name: p.grad for name, p in model.grid.named_parameters()}
    touched = {name: g.coalesce().indices()[0] for name, g in grids.items()}
    optimizer = model.make_optimizer(1.0)
    optimizer.step()
    torch.save(
        {
            "grads": {k: _dense(g) for k, g in grids.items()},
            "touched": touched,
            "background_grad": model.background_logit.grad,
            "params": {k: v.detach().clone() for k, v in model.state_dict().items()},
        },
        os.path.join(folder, f"rank{ctx.rank}.pt"),
    )
    distributed.shutdown(ctx)


def test_reduced_gradients_equal_the_whole_batch(tmp_path):
    """Two gloo ranks, each back-propagating its share of one batch, end with the whole batch's gradient
    (sparse grid rows: the union of both ranks' rows) and take the same LazyAdam step as one process."""
    distributed.spawn(2, _grad_worker, (str(tmp_path),), device="cpu")
    model, rays = _setup()
    model.train()
    _loss(model, rays, slice(0, TOTAL)).backward()
    expected = {name: p.grad for name, p in model.grid.named_parameters()}
    model.make_optimizer(1.0).step()
    ranks = [torch.load(tmp_path / f"rank{r}.pt", weights_only=True) for r in range(2)]
    for name, grad in expected.items():
        assert grad.is_sparse
        dense = _dense(grad)
        assert dense.abs().max() > 0
        torch.testing.assert_close(ranks[0]["grads"][name], dense, rtol=1e-5, atol=1e-7)
        assert torch.equal(ranks[0]["touched"][name], grad.coalesce().indices()[0])
        assert torch.equal(ranks[0]["grads"][name], ranks[1]["grads"][name])  # bit-identical on both ranks
    assert ranks[0]["background_grad"] is None  # unused parameter: no gradient, so Adam leaves it alone
    for key, value in model.state_dict().items():
        torch.testing.assert_close(ranks[0]["params"][key], value, rtol=1e-5, atol=1e-6)
        assert torch.equal(ranks[0]["params"][key], ranks[1]["params"][key])


# ------------------------------------------------------------------------- whole training runs
@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("object")
    write_synthetic("object", root, size=32, views=17, supersample=1)
    return root


def _cli_train(data, run, *extra: str) -> subprocess.CompletedProcess:
    options = [f"--model-option={k}={v}" for k, v in OPTIONS.items()]
    command = [
        sys.executable,
        "-m",
        "nerftwin",
        "--verbose",
        "train",
        str(data),
        "-o",
        str(run),
        "--ddp",
        "--nproc-per-node",
        "2",
        "--device",
        "cpu",
        "--batch-size",
        "512",
        "--log-every",
        "5",
        "--checkpoint-every",
        "1000",
        "--background",
        "learned",
        *options,
        *extra,
    ]
    result = subprocess.run(
        command, capture_output=True, text=True, timeout=300, env={**os.environ, "OMP_NUM_THREADS": "1"}
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert "drifted" not in result.stderr
    return result


def _losses(run) -> list[float]:
    return [json.loads(line)["loss"] for line in (run / "train_log.jsonl").read_text().splitlines()]


@pytest.mark.slow(40)
def test_two_rank_run_matches_one_process_and_resumes(data, tmp_path):
    """A 2-process gloo run with the same total batch and seed learns like one process.

    The ranks draw their rays with their own generators, so the DDP run is another random
    realisation of the same optimisation, not the same numbers: the tolerance is the spread between
    two single-process runs that differ only in their seed (3× its mean, over 8 logged points).
    """
    # a learned background: its (dense) gradient is all-reduced beside the grids' sparse ones
    cfg = TrainConfig(
        model="fast",
        max_steps=STEPS,
        batch_size=512,
        lr_decay_steps=10_000,
        precrop_steps=0,
        checkpoint_every=1000,
        log_every=5,
        device="cpu",
        background="learned",
    )
    dataset = load_dataset(data)
    train(dataset, tmp_path / "seed0", cfg, OPTIONS)
    train(dataset, tmp_path / "seed1", TrainConfig(**{**cfg.__dict__, "seed": 1}), OPTIONS)
    _cli_train(data, tmp_path / "ddp", "--max-steps", str(STEPS))

    single, other, ddp = _losses(tmp_path / "seed0"), _losses(tmp_path / "seed1"), _losses(tmp_path / "ddp")
    assert len(ddp) == len(single) == STEPS // 5  # one log, written by rank 0 only
    spread = sum(abs(a - b) for a, b in zip(single, other)) / len(single)
    gap = sum(abs(a - b) for a, b in zip(single, ddp)) / len(single)
    assert gap <= 3 * spread, (gap, spread, single, ddp)
    assert ddp[-1] < 0.7 * ddp[0]  # it learned (one process: 0.229 → 0.133 over these 40 steps)
    assert sorted(p.name for p in (tmp_path / "ddp").iterdir()) == [
        "checkpoint.pt",
        "config.json",
        "curves.png",
        "train_log.jsonl",
    ]

    full = torch.load(tmp_path / "ddp" / "checkpoint.pt", weights_only=True)
    assert full["step"] == STEPS and int(full["rng_state"]["ddp_world_size"]) == 2
    assert {"batch", "batch@1", "sample_cpu", "sample_cpu@1"} <= set(full["rng_state"])

    # stop half-way (after the grid grew at step 12), resume: the same weights as the uninterrupted run
    _cli_train(data, tmp_path / "resumed", "--max-steps", str(STEPS // 2))
    _cli_train(data, tmp_path / "resumed", "--max-steps", str(STEPS), "--resume")
    resumed = torch.load(tmp_path / "resumed" / "checkpoint.pt", weights_only=True)
    assert resumed["step"] == STEPS
    for key, value in full["model_state"].items():
        assert torch.equal(resumed["model_state"][key], value), key
    assert _losses(tmp_path / "resumed") == ddp
