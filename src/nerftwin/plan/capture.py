"""Structured capture plans around an object's box (002 §3: 12 longitudes × 30°, 9 latitudes × 20°)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from nerftwin.cameras import look_at
from nerftwin.errors import InputError


@dataclass
class CaptureConfig:
    """Options of ``nerftwin plan capture``."""

    longitudes: int = 12
    """Camera positions around the vertical axis, evenly spaced over 360°."""
    latitudes: int = 9
    """Elevation rings, evenly spaced over ``lat_range`` (both ends included)."""
    lat_range: tuple[float, float] = (-80.0, 80.0)
    """Lowest and highest elevation in degrees."""
    radius: float | None = None
    """Distance from the box centre; None = from ``fov_deg`` and ``fill``."""
    fov_deg: float = 60.0
    """Camera field of view (degrees) used to choose the radius."""
    fill: float = 0.8
    """Fraction of the field of view the box's bounding sphere should cover."""


def capture_radius(bbox_min: np.ndarray, bbox_max: np.ndarray, fov_deg: float, fill: float) -> float:
    """Distance at which the box's bounding sphere spans ``fill`` of the field of view."""
    if not 0 < fov_deg < 180:
        raise InputError(f"field of view must be in (0, 180) degrees, got {fov_deg}")
    if not 0 < fill <= 1:
        raise InputError(f"fill must be in (0, 1], got {fill}")
    sphere = 0.5 * float(np.linalg.norm(np.asarray(bbox_max) - np.asarray(bbox_min)))
    return sphere / np.sin(0.5 * fill * np.deg2rad(fov_deg))


def plan_capture(bbox_min: np.ndarray, bbox_max: np.ndarray, config: CaptureConfig = CaptureConfig()) -> dict[str, Any]:
    """Camera-to-world poses (OpenGL convention, world z up) looking at the box centre.

    Returns:
        poses.json's dict: box, centre, radius, and ``poses`` with name, longitude, latitude and
        ``transform_matrix`` (4×4), ordered ring by ring from the lowest latitude.
    """
    bbox_min, bbox_max = np.asarray(bbox_min, float), np.asarray(bbox_max, float)
    if not (bbox_min < bbox_max).all():
        raise InputError("bbox min must be below max on every axis")
    if config.longitudes < 1 or config.latitudes < 1:
        raise InputError(
            f"--longitudes and --latitudes must each be at least 1, got {config.longitudes} and {config.latitudes}"
        )
    lo, hi = config.lat_range
    if not -90 < lo <= hi < 90:
        raise InputError(f"latitude range must lie strictly inside (-90, 90) with low <= high, got {config.lat_range}")
    radius = (
        config.radius if config.radius is not None else capture_radius(bbox_min, bbox_max, config.fov_deg, config.fill)
    )
    if radius <= 0:
        raise InputError(f"radius must be positive, got {radius}")
    centre = 0.5 * (bbox_min + bbox_max)
    lats = np.linspace(lo, hi, config.latitudes) if config.latitudes > 1 else np.array([0.5 * (lo + hi)])
    lons = np.arange(config.longitudes) * 360.0 / config.longitudes
    poses = []
    for lat in lats:
        for lon in lons:
            la, lo_ = np.deg2rad(lat), np.deg2rad(lon)
            eye = centre + radius * np.array([np.cos(la) * np.cos(lo_), np.cos(la) * np.sin(lo_), np.sin(la)])
            poses.append(
                {
                    "name": f"capture_{len(poses):03d}",
                    "longitude_deg": float(lon),
                    "latitude_deg": float(lat),
                    "transform_matrix": look_at(eye, centre).tolist(),
                }
            )
    return {
        "convention": "opengl camera-to-world, world z up",
        "bbox_min": bbox_min.tolist(),
        "bbox_max": bbox_max.tolist(),
        "center": centre.tolist(),
        "radius": float(radius),
        "fov_deg": config.fov_deg,
        "longitudes": config.longitudes,
        "latitudes": lats.tolist(),
        "poses": poses,
    }


def write_capture_csv(path: str | os.PathLike[str], plan: dict[str, Any], suffix: str = ".png") -> Path:
    """Write the plan as the pose CSV ``nerftwin poses --from-csv --convention opengl`` reads
    (``file, tx, ty, tz, qx, qy, qz, qw``, camera-to-world; ``capture.pose_math.write_pose_csv``)."""
    from nerftwin.capture.pose_math import write_pose_csv

    files = [pose["name"] + suffix for pose in plan["poses"]]
    return write_pose_csv(path, files, np.array([pose["transform_matrix"] for pose in plan["poses"]]))
