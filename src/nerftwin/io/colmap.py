"""COLMAP sparse models (binary or text, read through pycolmap) as numpy arrays.

A model folder holds ``cameras``, ``images`` and ``points3D`` as ``.bin`` or ``.txt``. A folder of
numbered models (COLMAP's ``sparse/0``, ``sparse/1``, ...) is also accepted: the model with the
most registered images is taken, not model 0 (see nerfstudio#3435).

COLMAP poses are world-to-camera in the OpenCV convention (x right, y down, looking along +z);
pixel centres are at integer + 0.5, as in nerftwin, so principal points carry over unchanged.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from nerftwin.errors import FormatError, InputError

MODEL_FILES = ("cameras", "images", "points3D")

# COLMAP camera model → (nerftwin model, parameter names in COLMAP order).
_COLMAP_MODELS = {
    "SIMPLE_PINHOLE": ("PINHOLE", ("f", "cx", "cy")),
    "PINHOLE": ("PINHOLE", ("fx", "fy", "cx", "cy")),
    "SIMPLE_RADIAL": ("OPENCV", ("f", "cx", "cy", "k1")),
    "RADIAL": ("OPENCV", ("f", "cx", "cy", "k1", "k2")),
    "OPENCV": ("OPENCV", ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2")),
    "FULL_OPENCV": ("OPENCV", ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6")),
    "OPENCV_FISHEYE": ("OPENCV_FISHEYE", ("fx", "fy", "cx", "cy", "k1", "k2", "k3", "k4")),
    "SIMPLE_RADIAL_FISHEYE": ("OPENCV_FISHEYE", ("f", "cx", "cy", "k1")),
    "RADIAL_FISHEYE": ("OPENCV_FISHEYE", ("f", "cx", "cy", "k1", "k2")),
}


@dataclass
class ColmapModel:
    """The registered images, their cameras and the sparse points of one COLMAP model.

    Attributes:
        path: the model folder read.
        names: (N) image names (paths relative to COLMAP's image folder), sorted.
        image_ids: (N) COLMAP image ids.
        w2c: (N, 4, 4) world-to-camera poses, OpenCV camera axes.
        fx, fy, cx, cy: (N,) intrinsics in pixels.
        width, height: (N,) image sizes.
        distortion: (N, 6) (k1, k2, k3, k4, p1, p2) in nerftwin's layout.
        camera_model: nerftwin camera model ("PINHOLE", "OPENCV" or "OPENCV_FISHEYE").
        colmap_camera_model: COLMAP's model name (e.g. "SIMPLE_RADIAL").
        n_images_total: images in the model, registered or not.
        points_xyz: (P, 3) float64 sparse points (COLMAP world), by point id.
        points_rgb: (P, 3) uint8 colours.
        points_error: (P,) mean reprojection error in pixels.
        points_track_length: (P,) number of images that see each point.
        mean_reprojection_error: over all points, in pixels.
        observations: (K, 2) int64 rows (image index in ``names``, point index in ``points_xyz``):
            which registered image sees which point (the points' tracks).
    """

    path: Path
    names: list[str]
    image_ids: np.ndarray
    w2c: np.ndarray
    fx: np.ndarray
    fy: np.ndarray
    cx: np.ndarray
    cy: np.ndarray
    width: np.ndarray
    height: np.ndarray
    distortion: np.ndarray
    camera_model: str
    colmap_camera_model: str
    n_images_total: int
    points_xyz: np.ndarray
    points_rgb: np.ndarray
    points_error: np.ndarray
    points_track_length: np.ndarray
    mean_reprojection_error: float
    observations: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), dtype=np.int64))

    def __len__(self) -> int:
        return len(self.names)


def is_model_folder(path: str | os.PathLike[str]) -> bool:
    """True when ``path`` holds cameras, images and points3D as .bin or as .txt."""
    path = Path(path)
    return any(all((path / f"{name}{ext}").is_file() for name in MODEL_FILES) for ext in (".bin", ".txt"))


def find_models(path: str | os.PathLike[str]) -> list[Path]:
    """Model folders at ``path``: itself when it is one, else its sub-folders that are (sorted)."""
    path = Path(path)
    if not path.is_dir():
        raise InputError(f"COLMAP model folder not found: {path}")
    if is_model_folder(path):
        return [path]
    return sorted((p for p in path.iterdir() if p.is_dir() and is_model_folder(p)), key=lambda p: (len(p.name), p.name))


def _load_reconstruction(path: Path):  # -> pycolmap.Reconstruction
    import pycolmap

    try:
        return pycolmap.Reconstruction(str(path))
    except Exception as exc:  # pycolmap raises RuntimeError / ValueError on corrupt files
        raise FormatError(f"{path} is not a readable COLMAP model ({exc})") from exc


def largest_model(path: str | os.PathLike[str]) -> Path:
    """The model folder with the most registered images under ``path`` (ties: the lower number)."""
    models = find_models(path)
    if not models:
        raise InputError(f"{path} holds no COLMAP model (cameras, images, points3D as .bin or .txt)")
    if len(models) == 1:
        return models[0]
    sizes = [_load_reconstruction(m).num_reg_images() for m in models]
    return models[int(np.argmax(sizes))]


def camera_parameters(model_name: str, params: np.ndarray) -> tuple[str, float, float, float, float, np.ndarray]:
    """Convert COLMAP camera parameters to nerftwin's (model, fx, fy, cx, cy, distortion (6,)).

    Raises:
        FormatError: the COLMAP model has no equivalent (undistort the images first with
            COLMAP's ``image_undistorter`` and use the PINHOLE model it writes).
    """
    if model_name not in _COLMAP_MODELS:
        raise FormatError(
            f"COLMAP camera model {model_name} is not supported; use one of {', '.join(_COLMAP_MODELS)} "
            "or undistort the images first (colmap image_undistorter)"
        )
    model, names = _COLMAP_MODELS[model_name]
    params = np.asarray(params, dtype=np.float64)
    if len(params) != len(names):
        raise FormatError(f"COLMAP {model_name} camera has {len(params)} parameters, expected {len(names)}")
    p = dict(zip(names, params.tolist()))
    fx = p.get("fx", p.get("f"))
    fy = p.get("fy", p.get("f"))
    if model_name == "FULL_OPENCV" and any(p[k] != 0.0 for k in ("k4", "k5", "k6")):
        raise FormatError(
            "COLMAP FULL_OPENCV cameras with rational terms k4..k6 are not supported; "
            "undistort the images first (colmap image_undistorter)"
        )
    k = {key: p.get(key, 0.0) for key in ("k1", "k2", "k3", "k4", "p1", "p2")}
    if model == "OPENCV":
        k["k4"] = 0.0
    distortion = np.array([k["k1"], k["k2"], k["k3"], k["k4"], k["p1"], k["p2"]])
    return model, float(fx), float(fy), float(p["cx"]), float(p["cy"]), distortion


def read_colmap_model(path: str | os.PathLike[str]) -> ColmapModel:
    """Read a COLMAP model (binary or text) — or the largest model under a ``sparse/`` folder.

    Only registered images are returned, sorted by name.

    Raises:
        InputError: no model at ``path``.
        FormatError: the files are corrupt, cameras use different models, or a camera model has
            no nerftwin equivalent.
    """
    folder = largest_model(path)
    rec = _load_reconstruction(folder)
    images = sorted((rec.image(i) for i in rec.reg_image_ids()), key=lambda im: im.name)
    if not images:
        raise FormatError(f"the COLMAP model at {folder} has no registered images")
    n = len(images)
    w2c = np.tile(np.eye(4), (n, 1, 1))
    intr = np.zeros((n, 6))
    distortion = np.zeros((n, 6))
    models: set[str] = set()
    colmap_models: set[str] = set()
    for i, image in enumerate(images):
        w2c[i, :3, :] = image.cam_from_world().matrix()
        camera = rec.cameras[image.camera_id]
        colmap_name = camera.model.name
        model, fx, fy, cx, cy, dist = camera_parameters(colmap_name, camera.params)
        intr[i] = [fx, fy, cx, cy, camera.width, camera.height]
        distortion[i] = dist
        models.add(model)
        colmap_models.add(colmap_name)
    if len(models) > 1:
        raise FormatError(
            f"the COLMAP model at {folder} mixes camera models {sorted(colmap_models)}; "
            "nerftwin needs one model for all images"
        )
    points = [point for _, point in sorted(rec.points3D.items(), key=lambda item: item[0])]
    xyz = np.array([p.xyz for p in points], dtype=np.float64).reshape(-1, 3)
    rgb = np.array([p.color for p in points], dtype=np.uint8).reshape(-1, 3)
    error = np.array([p.error for p in points], dtype=np.float64)
    track = np.array([p.track.length() for p in points], dtype=np.int64)
    index = {im.image_id: i for i, im in enumerate(images)}
    seen = [(index[el.image_id], k) for k, p in enumerate(points) for el in p.track.elements if el.image_id in index]
    observations = np.array(seen, dtype=np.int64).reshape(-1, 2)
    return ColmapModel(
        path=folder,
        names=[im.name for im in images],
        image_ids=np.array([im.image_id for im in images], dtype=np.int64),
        w2c=w2c,
        fx=intr[:, 0],
        fy=intr[:, 1],
        cx=intr[:, 2],
        cy=intr[:, 3],
        width=intr[:, 4].astype(np.int64),
        height=intr[:, 5].astype(np.int64),
        distortion=distortion,
        camera_model=models.pop(),
        colmap_camera_model=sorted(colmap_models)[0],
        n_images_total=int(rec.num_images()),
        points_xyz=xyz,
        points_rgb=rgb,
        points_error=error,
        points_track_length=track,
        mean_reprojection_error=float(error.mean()) if len(error) else float("nan"),
        observations=observations,
    )


def copy_model(source: str | os.PathLike[str], target: str | os.PathLike[str], binary: bool = True) -> Path:
    """Write the model at ``source`` into the folder ``target`` (binary by default), replacing it whole.

    The model is written into a temporary folder beside ``target`` and renamed, so an interrupted
    copy never leaves a half model.
    """
    import shutil
    import tempfile

    rec = _load_reconstruction(Path(source))
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    try:
        if binary:
            rec.write_binary(str(tmp))
        else:
            rec.write_text(str(tmp))
        if target.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{target.name}.old.", dir=target.parent))
            old.rmdir()
            target.rename(old)
            tmp.rename(target)
            shutil.rmtree(old, ignore_errors=True)
        else:
            tmp.rename(target)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return target
