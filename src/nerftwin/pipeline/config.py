"""Settings of ``nerftwin run`` (one flat dataclass) and the presets per use case."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from nerftwin.errors import InputError

OBJECT_STEPS = ("isolate", "remove", "none")

QUALITIES: dict[str, dict[str, Any]] = {
    "draft": {
        "max_size": 800,
        "train_steps": 500,
        "train_seconds": 150.0,
        "num_points": 300_000,
        "mesh_resolution": 128,
    },
    "standard": {
        "max_size": 1600,
        "train_steps": 1300,
        "train_seconds": 300.0,
        "num_points": 1_000_000,
        "mesh_resolution": 192,
    },
    "best": {"max_size": 1600, "train_steps": 0, "train_seconds": 0.0, "num_points": 1_000_000, "mesh_resolution": 256},
}
"""Budgets by quality for the options left at ``None``: ``draft`` a quick look (a 100-frame video in
minutes on 2 cores), ``standard`` the demo's budget, ``best`` the model's full schedule
(``train_steps`` 0) with no time limit. Training stops at the steps or the seconds, whichever first."""


@dataclass
class RunConfig:
    """Options of ``nerftwin run``; ``None`` means "the preset's value" (see ``PRESETS``)."""

    preset: str = "tabletop"
    """object (one product, textured mesh), tabletop (green-screen parts), room (furniture removed by words),
    endoscope."""
    quality: str = "standard"
    """Budget: draft (500 steps ≤ 150 s, 800 px frames, 300 k points), standard (1300 steps ≤ 300 s) or best (the
    model's full schedule, no time limit); options given explicitly win."""
    # frames
    num_frames: int = 120
    """Candidate frames spread over a video (the papers use ~120)."""
    max_size: int | None = None
    """Longest side of the extracted frames in pixels (None: the quality's, 800 or 1600)."""
    drop_misaligned: bool = True
    """Drop frames whose colour channels are displaced (004)."""
    # poses
    matcher: str = "auto"
    """COLMAP matcher: sequential, exhaustive or auto."""
    mapper: str = "auto"
    """Mapper: incremental (COLMAP's), global (pycolmap's GLOMAP) or auto (incremental)."""
    camera_model: str = "SIMPLE_RADIAL"
    """COLMAP camera model shared by all frames (``SfmConfig.camera_model``)."""
    max_features: int = 8192
    """Most SIFT features per image."""
    accept_suspect: bool = False
    """Keep a reconstruction that does not verify (a fold, cameras behind their points): verdict
    ``suspect``, carried into the run's warnings and report, instead of stopping the run."""
    marker_size: float | None = None
    """Edge in metres of an ArUco marker (DICT_4X4_50) in view: scales the poses to metres."""
    masks: bool = False
    """Write HSV masks of the backdrop colour (003) and train on them."""
    # train
    model: str = "fast"
    """Radiance model kind (fast, vanilla)."""
    train_steps: int | None = None
    """Training steps (None: the quality's; 0: the model's default)."""
    train_seconds: float | None = None
    """Also stop training after this many seconds (None: the quality's; 0: no limit)."""
    background: str = "auto"
    """Training background: auto (learned for opaque images of an unbounded scene, else white), white, black, random
    or learned."""
    view_dependent: bool | None = None
    """View-dependent colour (the fast model's spherical harmonics of degree 1; None: the preset's). Off for matte
    scenes (the tabletop preset): a view-independent colour cannot fake a surface with a
    semi-transparent slab, which is what a green floor seen from a ring of cameras becomes."""
    downscale: int = 1
    """Train on images shrunk by this whole factor."""
    device: str = "auto"
    """auto, cpu or cuda."""
    checkpoint_every: int = 500
    """Write the training checkpoint every N steps (an interrupted run resumes from the last one)."""
    drop_missing: bool = True
    """Leave out frames whose image file is missing (each listed in a warning); False: stop with an error."""
    seed: int = 0
    """Seed of training, RANSAC and sampling."""
    lpips_weights: str | None = None
    """LPIPS weights file for eval (default $NERFTWIN_LPIPS_WEIGHTS; null LPIPS without)."""
    # export cloud
    num_points: int | None = None
    """Points of the exported whole-scene cloud at most (None: the quality's)."""
    min_accumulation: float = 0.5
    """Rendered opacity a pixel needs to become a point."""
    # objects
    objects_step: str | None = None
    """isolate (HSV → DBSCAN → recovery), remove (language query) or none (None: the preset's)."""
    # isolate
    eps: float | None = None
    """DBSCAN radius in world units (None: 0.02 m when metric, else 1.2 % of the scene box diagonal)."""
    min_points: int = 10
    """DBSCAN MinPts."""
    eps_density: float | None = None
    """DBSCAN ε from the cloud's density (× the MinPts-th neighbour distance, at most eps); 0 = off (None: the
    preset's, 2.5 for tabletop)."""
    objects: str | None = None
    """Which clusters are objects: all, largest or N (None: the preset's)."""
    drop_on_planes: bool | None = None
    """Keep points on the backdrop's planes out of DBSCAN whatever their colour (shadows, the marker) (None: the
    preset's; on for tabletop)."""
    # remove
    keep: str | None = None
    """Phrases to keep, separated by ';' (None: the heritage preset)."""
    remove: str | None = None
    """Phrases to remove, separated by ';' (None: the heritage preset)."""
    encoder: str = "openclip"
    """Image-text encoder: openclip (weights from --encoder-weights / $NERFTWIN_CLIP_WEIGHTS) or test (the synthetic
    scenes' calibration encoder)."""
    encoder_weights: str | None = None
    """Local OpenCLIP weights file (default $NERFTWIN_CLIP_WEIGHTS)."""
    # meshes
    mesh_resolution: int | None = None
    """Grid samples along the longest side of each object's box for marching cubes (None: the quality's)."""
    mesh_format: str = "glb"
    """glb, obj, ply or stl."""
    texture: bool | None = None
    """UV-unwrap and bake a texture (002) instead of vertex colours (None: the preset's)."""
    target_faces: int | None = None
    """Decimate each mesh to about this many faces."""
    # report
    report: bool = True
    """Write OUT/report.html."""

    def validate(self) -> None:
        """Raise InputError on values no stage could use."""
        if self.preset not in PRESETS:
            raise InputError(f"unknown preset {self.preset!r}; choose one of {', '.join(PRESETS)}")
        if self.quality not in QUALITIES:
            raise InputError(f"unknown quality {self.quality!r}; choose one of {', '.join(QUALITIES)}")
        if self.objects_step is not None and self.objects_step not in OBJECT_STEPS:
            raise InputError(f"objects step must be one of {', '.join(OBJECT_STEPS)}, got {self.objects_step!r}")
        if self.num_frames < 0 or (self.max_size is not None and self.max_size < 0):
            raise InputError("--num-frames and --max-size must be ≥ 0")
        if self.marker_size is not None and self.marker_size <= 0:
            raise InputError(f"--marker-size must be positive (metres), got {self.marker_size}")
        if self.train_steps is not None and self.train_steps < 0:
            raise InputError(f"--train-steps must be ≥ 0 (0: the model's default), got {self.train_steps}")
        if self.checkpoint_every < 1:
            raise InputError(f"--checkpoint-every must be at least 1, got {self.checkpoint_every}")
        if self.train_seconds is not None and self.train_seconds < 0:
            raise InputError(f"--train-seconds must be ≥ 0, got {self.train_seconds}")
        if self.eps_density is not None and self.eps_density < 0:
            raise InputError(f"--eps-density must be ≥ 0, got {self.eps_density}")
        if self.eps is not None and self.eps <= 0:
            raise InputError(f"--eps must be positive, got {self.eps}")
        if self.mesh_resolution is not None and self.mesh_resolution < 8:
            raise InputError(f"--mesh-resolution must be at least 8, got {self.mesh_resolution}")
        if self.mesh_format not in ("glb", "obj", "ply", "stl"):
            raise InputError(f"--mesh-format must be glb, obj, ply or stl, got {self.mesh_format!r}")


PRESETS: dict[str, dict[str, Any]] = {
    "tabletop": {
        "objects_step": "isolate",
        "objects": "all",
        "texture": False,
        "drop_on_planes": True,
        "eps_density": 2.5,
        "view_dependent": False,
    },
    "object": {
        "objects_step": "isolate",
        "objects": "largest",
        "texture": True,
        "drop_on_planes": False,
        "eps_density": 0.0,
        "view_dependent": True,
    },
    "room": {
        "objects_step": "remove",
        "objects": "all",
        "texture": False,
        "drop_on_planes": False,
        "eps_density": 0.0,
        "view_dependent": True,
    },
    "endoscope": {
        "objects_step": "none",
        "objects": "all",
        "texture": False,
        "drop_on_planes": False,
        "eps_density": 0.0,
        "view_dependent": True,
    },
}
"""Per-use-case values of the options left at ``None``: a green-screen tabletop of parts (000), one
product (002, textured mesh), a room whose furniture is removed by words (001), an endoscope video
with misaligned frames dropped (004)."""


def resolve(config: RunConfig) -> RunConfig:
    """A copy of ``config`` with every ``None`` option the preset and the quality set filled in, validated."""
    config.validate()
    preset = {**PRESETS[config.preset], **QUALITIES[config.quality]}
    values = dataclasses.asdict(config)
    for key, value in preset.items():
        if values.get(key) is None:
            values[key] = value
    resolved = RunConfig(**values)
    resolved.validate()
    return resolved
