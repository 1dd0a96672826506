"""LPIPS (Zhang et al. 2018, v0.1; 004 Eq. 15) in plain torch, with weights from a local file.

The backbone (AlexNet or VGG-16 feature layers) and the linear heads are defined here; the
weights are a tensors-only file written by ``python -m nerftwin.evaluate.lpips_weights`` and are
loaded with ``torch.load(weights_only=True)``. Nothing is downloaded at run time: the weights are
``--lpips-weights PATH``, else ``$NERFTWIN_LPIPS_WEIGHTS``, else the file ``nerftwin setup-weights``
(run by ``make setup``) wrote (``default_weights_path``); without any, LPIPS is
reported as null with the reason.
"""

from __future__ import annotations

import os
from pathlib import Path

import torch
from torch import nn

from nerftwin.errors import CheckpointError, InputError
from nerftwin.resources import CACHE_ENV, cache_dir  # noqa: F401 - CACHE_ENV: the name callers know it by

LPIPS_FORMAT = "nerftwin-lpips"
LPIPS_VERSION = 1
ENV_VAR = "NERFTWIN_LPIPS_WEIGHTS"
WEIGHTS_NAME = "lpips_alex.pt"


def default_weights_path() -> Path:
    """The LPIPS (AlexNet) weights file ``eval`` uses when none is named."""
    return cache_dir() / WEIGHTS_NAME


NETS = {
    # (out channels, kernel, stride, padding, max-pool before this conv), taps after each listed ReLU
    "alex": {
        "convs": [
            (64, 11, 4, 2, False),
            (192, 5, 1, 2, True),
            (384, 3, 1, 1, True),
            (256, 3, 1, 1, False),
            (256, 3, 1, 1, False),
        ],
        "taps": [0, 1, 2, 3, 4],
    },
    "vgg": {
        "convs": [
            (64, 3, 1, 1, False),
            (64, 3, 1, 1, False),
            (128, 3, 1, 1, True),
            (128, 3, 1, 1, False),
            (256, 3, 1, 1, True),
            (256, 3, 1, 1, False),
            (256, 3, 1, 1, False),
            (512, 3, 1, 1, True),
            (512, 3, 1, 1, False),
            (512, 3, 1, 1, False),
            (512, 3, 1, 1, True),
            (512, 3, 1, 1, False),
            (512, 3, 1, 1, False),
        ],
        "taps": [1, 3, 6, 9, 12],
    },
}
"""Backbones: AlexNet pools 3×3 stride 2, VGG-16 pools 2×2 stride 2 (both before the marked convs)."""


class LPIPS(nn.Module):
    """LPIPS distance: unit-normalised backbone features, squared differences, learned channel
    weights, spatial mean, summed over five layers. Input images in [0, 1]."""

    def __init__(self, net: str = "alex") -> None:
        super().__init__()
        if net not in NETS:
            raise InputError(f"LPIPS network must be one of {', '.join(NETS)}, got {net!r}")
        self.net = net
        spec = NETS[net]
        convs, in_ch = [], 3
        for out_ch, k, s, p, _ in spec["convs"]:
            convs.append(nn.Conv2d(in_ch, out_ch, k, s, p))
            in_ch = out_ch
        self.convs = nn.ModuleList(convs)
        self.pool_before = [c[4] for c in spec["convs"]]
        self.taps = spec["taps"]
        self.lins = nn.ModuleList([nn.Conv2d(spec["convs"][t][0], 1, 1, bias=False) for t in self.taps])
        self.register_buffer("shift", torch.tensor([-0.030, -0.088, -0.188]).view(1, 3, 1, 1))
        self.register_buffer("scale", torch.tensor([0.458, 0.448, 0.450]).view(1, 3, 1, 1))

    def features(self, x: torch.Tensor) -> list[torch.Tensor]:
        """(B, 3, H, W) images in [0, 1] → the five tapped ReLU activations."""
        h = ((x * 2.0 - 1.0) - self.shift) / self.scale
        taps = []
        for i, conv in enumerate(self.convs):
            if self.pool_before[i]:
                h = nn.functional.max_pool2d(h, 3, 2) if self.net == "alex" else nn.functional.max_pool2d(h, 2, 2)
            h = torch.relu(conv(h))
            if i in self.taps:
                taps.append(h)
        return taps

    def forward(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) images in [0, 1] (both) → (B,) distances (0 for identical images)."""
        total = torch.zeros(len(x), device=x.device, dtype=x.dtype)
        for lin, fx, fy in zip(self.lins, self.features(x), self.features(y)):
            nx = fx / (fx.pow(2).sum(dim=1, keepdim=True).sqrt() + 1e-10)
            ny = fy / (fy.pow(2).sum(dim=1, keepdim=True).sqrt() + 1e-10)
            total = total + lin((nx - ny) ** 2).mean(dim=(1, 2, 3))
        return total

    @property
    def min_size(self) -> int:
        """Smallest image side the backbone accepts (AlexNet 31 px, VGG 16 px)."""
        return 31 if self.net == "alex" else 16

    @torch.no_grad()
    def distance(self, a, b) -> float:
        """LPIPS between two (H, W, 3) images in [0, 1] (numpy or torch), each side ≥ ``min_size``."""
        if min(a.shape[0], a.shape[1]) < self.min_size:
            raise InputError(
                f"LPIPS ({self.net}) needs images of at least {self.min_size} px per side, "
                f"got {a.shape[1]}×{a.shape[0]}"
            )
        device = self.shift.device
        ta = torch.as_tensor(a, dtype=torch.float32, device=device).permute(2, 0, 1)[None]
        tb = torch.as_tensor(b, dtype=torch.float32, device=device).permute(2, 0, 1)[None]
        return float(self(ta, tb)[0])


def save_lpips(model: LPIPS, path: str | os.PathLike[str]) -> Path:
    """Write a tensors-only LPIPS weights file (atomically)."""
    from nerftwin.io.atomic import atomic_path

    payload = {
        "format": LPIPS_FORMAT,
        "version": LPIPS_VERSION,
        "net": model.net,
        "state": {k: v.detach().cpu() for k, v in model.state_dict().items() if k not in ("shift", "scale")},
    }
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)
    return Path(path)


def load_lpips(path: str | os.PathLike[str], device: torch.device | str = "cpu") -> LPIPS:
    """Load an LPIPS weights file written by ``save_lpips`` / the converter (``weights_only=True``)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"LPIPS weights not found: {path}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise CheckpointError(
            f"{path} is not a readable LPIPS weights file ({type(exc).__name__}); "
            "convert it with python -m nerftwin.evaluate.lpips_weights"
        ) from exc
    if not isinstance(payload, dict) or payload.get("format") != LPIPS_FORMAT:
        raise CheckpointError(
            f"{path} is not a nerftwin LPIPS weights file; convert it with python -m nerftwin.evaluate.lpips_weights"
        )
    if payload.get("version") != LPIPS_VERSION:
        raise CheckpointError(
            f"{path} is LPIPS weights version {payload.get('version')}, this nerftwin reads {LPIPS_VERSION}; "
            "convert it again"
        )
    model = LPIPS(payload["net"])
    try:
        model.load_state_dict(payload["state"], strict=False)
        missing = [k for k in model.state_dict() if k not in payload["state"] and k not in ("shift", "scale")]
        if missing:
            raise KeyError(", ".join(missing[:3]))
    except (RuntimeError, KeyError) as exc:
        raise CheckpointError(f"{path} does not fit the LPIPS {payload['net']} network ({exc})") from exc
    return model.to(device).eval()


def lpips_weights_path(explicit: str | os.PathLike[str] | None = None) -> tuple[Path | None, str]:
    """The LPIPS weights file to use and why: ``explicit``, else ``$NERFTWIN_LPIPS_WEIGHTS``, else the
    one ``nerftwin setup-weights`` wrote.

    Returns:
        (path or None, a reason when None).
    """
    if explicit:
        return Path(explicit), ""
    env = os.environ.get(ENV_VAR)
    if env:
        return Path(env), ""
    default = default_weights_path()
    if default.is_file():
        return default, ""
    return (
        None,
        f"no LPIPS weights: run nerftwin setup-weights (make setup does), pass --lpips-weights PATH or set {ENV_VAR}",
    )
