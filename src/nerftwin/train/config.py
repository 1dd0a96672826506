"""Training settings (``TrainConfig``): one flat dataclass, importable without torch (the command line builds its
options from it), checked when built."""

from __future__ import annotations

from dataclasses import dataclass

from nerftwin.errors import InputError

DEFAULT_LR = 5e-4
"""Initial Adam learning rate of the original NeRF."""
BASE_SCHEDULE = {"max_steps": 50_000, "batch_size": 1024, "lr_decay_steps": 250_000, "precrop_steps": 500}
"""The original NeRF's schedule (003): what a ``TrainConfig`` field left at None takes when the model sets no value of
its own (``field.registry.train_defaults``)."""


@dataclass
class TrainConfig:
    """Training configuration (defaults: the original NeRF / 003's settings)."""

    model: str = "vanilla"
    """Model kind (``field.registry.MODELS``): fast (voxel grids, minutes on a CPU) or vanilla (the reference NeRF)."""
    max_steps: int | None = None
    """Stop after this many optimisation steps (None: the model's; fast 5000, vanilla 50 000 as 003)."""
    max_seconds: float = 0.0
    """Also stop after this much training time in seconds (0: no time limit)."""
    growth_min_steps: int = 20
    """With ``max_seconds``: a grid growth (coarse-to-fine) is skipped when fewer than this many steps are expected
    after it (``train.trainer.steps_after_growth``): a field just grown renders softer than the one before for its
    first ~20 steps at the new resolution (0: always grow)."""
    batch_size: int | None = None
    """Rays per step, drawn at random across all training images (None: the model's; fast 4096, vanilla 1024)."""
    lr: float = DEFAULT_LR
    """Initial Adam learning rate."""
    lr_decay_steps: int | None = None
    """Steps over which the learning rate falls by ``lr_decay_factor`` (exponentially; None: the model's, fast
    10 000, vanilla 250 000)."""
    lr_decay_factor: float = 0.1
    """Learning-rate factor reached after ``lr_decay_steps`` steps."""
    seed: int = 0
    """Seed of the weights, the ray batches and the sample jitter."""
    device: str = "auto"
    """auto (CUDA when available), cpu or cuda."""
    background: str = "white"
    """Colour behind the scene: white, black, random (per ray; needs alpha or masks), learned, or
    auto (learned for opaque images of an unbounded scene, white otherwise: ``auto_background``)."""
    mask_mode: str = "loss"
    """Masks: loss (train on mask pixels only), alpha (mask as alpha over the background), ignore."""
    contraction: str = "auto"
    """Scene contraction: auto (none with a scene box, L∞ otherwise), none, l2 or linf."""
    near_plane: float = 0.05
    """Closest sample distance, in the normalised frame."""
    far_plane: float = 1000.0
    """Farthest sample distance for unbounded (contracted) scenes, in the normalised frame."""
    downscale: int = 1
    """Shrink training images by this whole factor (cameras follow)."""
    precrop_steps: int | None = None
    """For the first N steps draw rays only from the images' central crop (original NeRF's warm-up
    for object captures: a mostly empty background otherwise drives the density to zero; None: the model's, fast 0,
    vanilla 500)."""
    precrop_fraction: float = 0.5
    """Side of that central crop as a fraction of the image side."""
    checkpoint_every: int = 1000
    """Write ``checkpoint.pt`` every this many steps (and at the end)."""
    checkpoint_minutes: float = 2.0
    """Also write it when this many minutes of training have passed since the last one (0: by steps
    only): a killed run loses at most that much."""
    log_every: int = 10
    """Append a line to ``train_log.jsonl`` every this many steps."""
    chunk: int = 8192
    """Rays per forward pass when rendering whole images (memory, not results)."""
    scene_box: tuple[float, ...] | None = None
    """World scene box (min_x, min_y, min_z, max_x, max_y, max_z) overriding the one found
    (``train.bounds.find_bounds``); None: found from the data."""
    max_memory: float = 0.0
    """Memory limit in GB: the grid takes at most a quarter of it (0: a 1 GB grid); the grid's resolution otherwise
    follows the pixel footprint."""

    def __post_init__(self) -> None:
        from nerftwin.field.registry import MODELS, train_defaults
        from nerftwin.render.volume import BACKGROUNDS
        from nerftwin.train.rays import MASK_MODES

        if self.model not in MODELS:
            raise InputError(f"unknown model {self.model!r}; choose one of {', '.join(sorted(MODELS))}")
        for name, value in {**BASE_SCHEDULE, **train_defaults(self.model)}.items():
            if getattr(self, name) is None:
                setattr(self, name, value)
        if (
            self.max_steps < 0
            or self.batch_size < 1
            or self.checkpoint_every < 1
            or not self.checkpoint_minutes >= 0
            or self.log_every < 1
            or self.chunk < 1
        ):
            raise InputError(
                "max_steps and checkpoint_minutes must be ≥ 0 and batch_size, checkpoint_every, log_every, chunk ≥ 1"
            )
        if self.max_seconds < 0:
            raise InputError(f"max_seconds must be ≥ 0, got {self.max_seconds}")
        if self.growth_min_steps < 0:
            raise InputError(f"growth_min_steps must be ≥ 0, got {self.growth_min_steps}")
        if self.lr <= 0 or self.lr_decay_steps < 1 or not 0 < self.lr_decay_factor <= 1:
            raise InputError("need lr > 0, lr_decay_steps ≥ 1 and 0 < lr_decay_factor ≤ 1")
        if self.background not in BACKGROUNDS + ("auto",):
            raise InputError(f"background must be one of {', '.join(BACKGROUNDS)} or auto, got {self.background!r}")
        if self.mask_mode not in MASK_MODES:
            raise InputError(f"mask_mode must be one of {', '.join(MASK_MODES)}, got {self.mask_mode!r}")
        if self.device not in ("auto", "cpu", "cuda"):
            raise InputError(f"device must be auto, cpu or cuda, got {self.device!r}")
        if self.downscale < 1:
            raise InputError(f"downscale must be ≥ 1, got {self.downscale}")
        if self.precrop_steps < 0 or not 0 < self.precrop_fraction <= 1:
            raise InputError("need precrop_steps ≥ 0 and 0 < precrop_fraction ≤ 1")
        if self.scene_box is not None:
            box = tuple(float(v) for v in self.scene_box)
            if len(box) != 6 or not all(hi > lo for lo, hi in zip(box[:3], box[3:])):
                raise InputError(
                    f"scene_box must be 6 numbers min_x,min_y,min_z,max_x,max_y,max_z with max > min, got {list(box)}"
                )
            self.scene_box = box
        if self.max_memory < 0:
            raise InputError(f"max_memory must be ≥ 0 GB, got {self.max_memory}")
