"""Data-parallel training with ``torch.distributed``: one process per GPU (NCCL) or per CPU share (gloo).

Every rank holds the whole model and the whole ray pool. Each step, rank r draws its share of
the total batch with its own generator (``rank_seed``), renders it and back-propagates the mean
loss of its rays; ``reduce_gradients`` then sums the gradients of all ranks, each weighted by its
share of the batch, so every rank holds the gradient of the mean loss over the whole batch and
applies the same update. The fast model's grids have sparse gradients (only the rows a batch
touched): they are all-reduced densely together with a "touched" mask, and handed back to its
``LazyAdam`` as sparse gradients of the rows touched on *any* rank, which is what a single process
with the whole batch would update. Occupancy and coarse-to-fine growth are computed by each rank
from its parameters; those stay identical because every rank applies identical updates, and
``check_in_sync`` verifies it (re-broadcasting rank 0's state if they ever drift) before each
checkpoint. Only rank 0 writes the log and the checkpoint; the checkpoint keeps every rank's
random-generator state, so a resume with the same number of processes continues exactly.

Launch with ``torchrun --nproc-per-node N -m nerftwin train ...`` (``context_from_env``) or let
``nerftwin train --ddp`` start the processes itself (``spawn``).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch
import torch.distributed as dist

from nerftwin import errors
from nerftwin.errors import InputError, NerftwinError

INIT_ENV = "NERFTWIN_DDP_INIT"
"""Environment variable with the rendezvous URL of processes started by ``spawn`` (file://...)."""


@dataclass
class DistContext:
    """Who this process is in a data-parallel run; a world of one does nothing (the default)."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    backend: str | None = None
    """"gloo" or "nccl" once the process group is up; None for a single process."""

    @property
    def is_main(self) -> bool:
        """True on rank 0, the process that writes logs and checkpoints."""
        return self.rank == 0

    @property
    def active(self) -> bool:
        """True when there are other ranks to talk to."""
        return self.backend is not None and self.world_size > 1

    # ------------------------------------------------------------------ batches and randomness
    def rank_seed(self, seed: int, step: int = 0) -> int:
        """Seed of this rank's generators: ``seed`` itself on rank 0 of a fresh run (so a world of
        one is exactly a single-process run), a well-mixed function of (seed, rank, step) otherwise."""
        if self.rank == 0 and step == 0:
            return seed
        mixed = (seed * 0x9E3779B97F4A7C15 + (self.rank + 1) * 0xBF58476D1CE4E5B9 + step * 0x94D049BB133111EB) % (
            2**63 - 1
        )
        return int(mixed)

    def local_batch(self, total: int) -> int:
        """Rays this rank draws of a ``total`` batch (the remainder goes to the lowest ranks)."""
        if total < self.world_size:
            raise InputError(
                f"batch size {total} is smaller than the {self.world_size} training processes; raise --batch-size"
            )
        return total // self.world_size + (1 if self.rank < total % self.world_size else 0)

    def restore_rng(
        self, generator: torch.Generator, states: dict[str, torch.Tensor], key: str, seed: int, step: int
    ) -> None:
        """Set ``generator`` to this rank's saved state (key, or key@rank), else reseed it for (seed, rank, step)."""
        name = key if self.rank == 0 else f"{key}@{self.rank}"
        if name in states:
            generator.set_state(states[name])
        elif self.rank > 0:  # a checkpoint from another world size or an interrupt: a fresh, distinct stream
            generator.manual_seed(self.rank_seed(seed, step) + (1 if key.startswith("sample") else 0))

    def gather_rng(self, states: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Every rank's generator states, on rank 0 as ``key`` (rank 0) and ``key@r``; collective."""
        if not self.active:
            return dict(states)
        out = dict(states)
        for key in sorted(states):
            local = states[key].to(self._device(), torch.uint8)
            parts = [torch.empty_like(local) for _ in range(self.world_size)]
            dist.all_gather(parts, local)
            out.update({f"{key}@{r}": parts[r].cpu() for r in range(1, self.world_size)})
        out["ddp_world_size"] = torch.tensor(self.world_size)
        return out

    # ----------------------------------------------------------------------------- collectives
    def _device(self) -> torch.device:
        return torch.device("cuda", torch.cuda.current_device()) if self.backend == "nccl" else torch.device("cpu")

    def broadcast_model(self, model: torch.nn.Module) -> None:
        """Copy rank 0's parameters and buffers to every rank; collective."""
        if not self.active:
            return
        with torch.no_grad():
            for tensor in list(model.parameters()) + list(model.buffers()):
                self._broadcast_(tensor.data)

    def broadcast_array(self, array: np.ndarray) -> np.ndarray:
        """Rank 0's float array of the same shape on every rank (collective); the array itself when alone."""
        if not self.active:
            return array
        tensor = torch.as_tensor(np.asarray(array, dtype=np.float64), device=self._device()).clone()
        self._broadcast_(tensor)
        return tensor.cpu().numpy()

    def _broadcast_(self, tensor: torch.Tensor) -> None:
        if tensor.dtype == torch.bool:  # gloo has no bool collectives
            as_bytes = tensor.to(torch.uint8)
            dist.broadcast(as_bytes, src=0)
            tensor.copy_(as_bytes.bool())
        else:
            dist.broadcast(tensor, src=0)

    def reduce_gradients(self, model: torch.nn.Module, weight: float) -> None:
        """Replace each parameter's gradient by Σ_r weight_r · grad_r over all ranks; collective.

        ``weight`` is this rank's share of the total batch (local rays / total rays), so the result
        is the gradient of the whole batch's mean loss. A parameter without a gradient on every
        rank keeps none (Adam would otherwise move it); sparse row gradients stay sparse, over the
        rows touched on any rank.
        """
        if not self.active:
            return
        params = [p for p in model.parameters() if p.requires_grad]
        kinds = torch.tensor(
            [0 if p.grad is None else (2 if p.grad.is_sparse else 1) for p in params],
            dtype=torch.float32,
            device=self._device(),
        )
        dist.all_reduce(kinds, op=dist.ReduceOp.MAX)
        dense = [p for p, kind in zip(params, kinds.tolist()) if kind == 1]
        if dense:
            grads = [p.grad if p.grad is not None else torch.zeros_like(p) for p in dense]
            flat = torch.cat([g.reshape(-1) for g in grads]) * weight
            dist.all_reduce(flat)
            offset = 0
            for p in dense:
                p.grad = flat[offset : offset + p.numel()].view_as(p).clone()
                offset += p.numel()
        for p, kind in zip(params, kinds.tolist()):
            if kind == 2:
                p.grad = self._reduce_sparse(p, weight)

    def _reduce_sparse(self, p: torch.Tensor, weight: float) -> torch.Tensor:
        """All-reduce a (V, C) table's row-sparse gradient densely with a touched-row mask; sparse again after."""
        if p.dim() != 2:
            raise NerftwinError(
                f"distributed training supports row-sparse gradients of 2-D tables only, "
                f"got a {tuple(p.shape)} parameter"
            )
        width = p.shape[1]
        buffer = torch.zeros(p.shape[0], width + 1, dtype=p.dtype, device=p.device)
        grad = p.grad
        if grad is not None:
            if not grad.is_sparse:
                raise NerftwinError(
                    "a parameter has sparse gradients on some ranks and dense ones on others; report this as a bug"
                )
            rows = grad._indices()[0]
            buffer[:, :width].index_add_(0, rows, grad._values().reshape(len(rows), width) * weight)
            buffer[rows, width] = 1.0
        dist.all_reduce(buffer)
        touched = (buffer[:, width] > 0).nonzero().squeeze(1)
        return torch.sparse_coo_tensor(
            touched[None], buffer[touched, :width], p.shape, is_coalesced=True, check_invariants=False
        )

    def average(self, values: Sequence[float], weight: float) -> list[float]:
        """Σ_r weight_r · values_r over ranks (the whole batch's mean of per-rank means); collective."""
        if not self.active:
            return [float(v) for v in values]
        tensor = torch.tensor([float(v) * weight for v in values], dtype=torch.float64, device=self._device())
        dist.all_reduce(tensor)
        return tensor.tolist()

    def agree(self, flag: bool) -> bool:
        """True on every rank when it is true on any (e.g. a time budget); collective."""
        if not self.active:
            return bool(flag)
        tensor = torch.tensor([1.0 if flag else 0.0], device=self._device())
        dist.all_reduce(tensor, op=dist.ReduceOp.MAX)
        return bool(tensor.item() > 0)

    def check_in_sync(self, model: torch.nn.Module) -> bool:
        """Compare a fingerprint of every parameter and buffer with rank 0's; if any rank differs,
        re-broadcast rank 0's state. Returns True when the ranks were in sync; collective."""
        if not self.active:
            return True
        with torch.no_grad():
            tensors = list(model.parameters()) + list(model.buffers())
            local = torch.stack(
                [t.detach().double().sum() for t in tensors] + [t.detach().double().abs().sum() for t in tensors]
            ).to(self._device())
        parts = [torch.empty_like(local) for _ in range(self.world_size)]
        dist.all_gather(parts, local)
        in_sync = all(torch.equal(parts[0], part) for part in parts[1:])
        if not in_sync:
            self.broadcast_model(model)
        return in_sync

    def barrier(self) -> None:
        """Wait for every rank; collective."""
        if self.active:
            dist.barrier()


SINGLE = DistContext()
"""The single-process context (what the trainer uses unless told otherwise)."""


def launched_by_torchrun() -> bool:
    """True when this process is one rank of a multi-process launch (torchrun or ``spawn``)."""
    return int(os.environ.get("WORLD_SIZE", "1")) > 1


def context_from_env(device: str = "auto") -> DistContext:
    """Join the process group described by torchrun's environment (RANK, WORLD_SIZE, LOCAL_RANK, ...).

    Uses NCCL when training on CUDA (each process takes GPU LOCAL_RANK) and gloo on the CPU.
    Returns ``SINGLE`` when the world has one process.
    """
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return SINGLE
    rank, local_rank = int(os.environ["RANK"]), int(os.environ.get("LOCAL_RANK", "0"))
    cuda = device == "cuda" or (device == "auto" and torch.cuda.is_available())
    if cuda:
        if not torch.cuda.is_available():
            raise InputError("--device cuda: no CUDA GPU is available to PyTorch here; use --device cpu or auto")
        if local_rank >= torch.cuda.device_count():
            raise InputError(
                f"process {local_rank} on this node has no GPU ({torch.cuda.device_count()} visible); "
                "start at most one process per GPU"
            )
        torch.cuda.set_device(local_rank)
    backend = "nccl" if cuda else "gloo"
    if not dist.is_initialized():
        dist.init_process_group(backend, init_method=os.environ.get(INIT_ENV, "env://"), rank=rank, world_size=world)
    return DistContext(rank=rank, world_size=world, local_rank=local_rank, backend=backend)


def shutdown(ctx: DistContext) -> None:
    """Leave the process group (after the last collective)."""
    if ctx.active and dist.is_initialized():
        dist.destroy_process_group()


def default_nproc(device: str) -> int:
    """Processes for ``--ddp`` without a count: one per visible GPU on CUDA, 2 on the CPU."""
    if device == "cuda" or (device == "auto" and torch.cuda.is_available()):
        return max(1, torch.cuda.device_count())
    return 2


def _spawned(
    local_rank: int, world: int, init: str, error_dir: str, threads: int, target: Callable[..., Any], args: tuple
) -> None:
    os.environ.update(
        {
            "RANK": str(local_rank),
            "LOCAL_RANK": str(local_rank),
            "WORLD_SIZE": str(world),
            "LOCAL_WORLD_SIZE": str(world),
            INIT_ENV: init,
        }
    )
    if threads > 0:
        torch.set_num_threads(threads)
    try:
        target(*args)
    except NerftwinError as exc:
        Path(error_dir, f"rank{local_rank}.txt").write_text(f"{type(exc).__name__}\n{exc}", encoding="utf-8")
        raise SystemExit(1) from None


def spawn(nproc: int, target: Callable[..., Any], args: tuple = (), device: str = "auto") -> None:
    """Run ``target(*args)`` in ``nproc`` new processes that form one process group on this machine.

    Each process sees torchrun's variables (RANK, LOCAL_RANK, WORLD_SIZE) so ``target`` can call
    ``context_from_env``; the rendezvous is a file in a temporary folder (no port to pick). On the
    CPU the cores are divided between the processes. When a process fails, the others are stopped
    and its error is raised here (the same ``NerftwinError`` class, naming the rank).
    """
    import torch.multiprocessing as mp
    from torch.multiprocessing.spawn import ProcessException

    if nproc < 1:
        raise InputError(f"--nproc-per-node must be at least 1, got {nproc}")
    cuda = device == "cuda" or (device == "auto" and torch.cuda.is_available())
    if cuda and nproc > torch.cuda.device_count():
        raise InputError(f"{nproc} processes but {torch.cuda.device_count()} GPUs: start at most one process per GPU")
    threads = 0 if cuda else max(1, (os.cpu_count() or 1) // nproc)
    folder = tempfile.mkdtemp(prefix="nerftwin-ddp-")
    try:
        init = Path(folder, "rendezvous").as_uri()
        try:
            mp.start_processes(
                _spawned,
                args=(nproc, init, folder, threads, target, tuple(args)),
                nprocs=nproc,
                join=True,
                start_method="spawn",
            )
        except ProcessException as exc:
            raise _rank_error(Path(folder), exc) from None
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def _rank_error(folder: Path, exc: Exception) -> NerftwinError:
    """The error a failed rank recorded (its own class and message), else one naming the exit."""
    for path in sorted(folder.glob("rank*.txt")):
        name, _, message = path.read_text(encoding="utf-8").partition("\n")
        kind = getattr(errors, name, NerftwinError)
        if not (isinstance(kind, type) and issubclass(kind, NerftwinError)):
            kind = NerftwinError
        return kind(f"training process {path.stem[4:]}: {message}")
    return NerftwinError(
        f"a training process failed ({exc}); run again with --verbose, or with torchrun, to see its traceback"
    )
