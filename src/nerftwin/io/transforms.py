"""transforms.json: nerfstudio / instant-ngp (read and write) and Blender / NeRF-synthetic (read and write).

nerfstudio keys: ``w, h, fl_x, fl_y, cx, cy, camera_model, k1, k2, k3, k4, p1, p2`` at the top level
or per frame, ``frames[]`` with ``file_path``, ``transform_matrix`` (OpenGL camera-to-world) and
optional ``mask_path``; optional ``train_filenames`` / ``val_filenames`` / ``test_filenames``.
instant-ngp adds ``aabb_scale``, ``scale``, ``offset``, ``camera_angle_x`` and per-frame
``sharpness``. Blender: ``transforms_{train,val,test}.json`` with ``camera_angle_x`` and file paths
without extension. nerftwin adds ``metric`` (bool) and ``scene_box`` (``{"min": [x,y,z], "max": [...]}``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from nerftwin.cameras import DISTORTION_KEYS, Cameras, focal_from_fov
from nerftwin.errors import FormatError, InputError
from nerftwin.io.atomic import write_json_atomic
from nerftwin.io.images import IMAGE_SUFFIXES, read_image_size
from nerftwin.io.jsonfile import read_frames_document
from nerftwin.io.paths import relative_to_root, resolve_inside

SPLITS = ("train", "val", "test")
BLENDER_SCENE_BOX = np.array([[-1.5, -1.5, -1.5], [1.5, 1.5, 1.5]])
"""The NeRF-synthetic scenes lie inside this box (nerfstudio's Blender parser uses the same)."""
RIGID_TOLERANCE = 1e-2
"""Largest |RᵀR − I| entry of a frame's rotation still accepted (float rounding of real files is ~1e-6)."""
_FRAME_KEYS = {
    "file_path",
    "transform_matrix",
    "mask_path",
    "w",
    "h",
    "fl_x",
    "fl_y",
    "cx",
    "cy",
    "camera_angle_x",
    "camera_angle_y",
    *DISTORTION_KEYS,
}


@dataclass
class TransformsData:
    """What a transforms file says.

    Attributes:
        root: the data folder that frame paths are relative to.
        cameras: all frames' cameras, in file order.
        image_paths: (N) resolved image paths.
        mask_paths: (N) resolved mask paths or None per frame.
        splits: split name -> (K,) frame indices, when the file(s) define splits; else None.
        scene_box: (2, 3) world-space box (min, max) when the file says one, else None.
        metric: True / False when the file says, else None.
        metadata: the other top-level keys, unchanged (``aabb_scale``, ``applied_transform``, ...).
        frame_extras: per-frame keys beyond the standard ones (``sharpness``, ``colmap_im_id``, ...).
        format: "nerfstudio" or "blender".
    """

    root: Path
    cameras: Cameras
    image_paths: list[Path]
    mask_paths: list[Path | None]
    splits: dict[str, np.ndarray] | None = None
    scene_box: np.ndarray | None = None
    metric: bool | None = None
    metadata: dict[str, Any] = field(default_factory=dict)
    frame_extras: list[dict[str, Any]] = field(default_factory=list)
    format: str = "nerfstudio"


def _load_json(path: Path, allow_empty: bool = False) -> dict[str, Any]:
    if not path.is_file():
        raise InputError(f"transforms file not found: {path}")
    data = read_frames_document(path, "; is it a nerfstudio / instant-ngp / Blender transforms file?")
    if not data["frames"] and not allow_empty:
        raise FormatError(f"{path} lists no frames")
    return data


def _image_path(root: Path, file_path: str, source: Path, index: int) -> Path:
    """Resolve a frame's image path; Blender-style paths without an extension get ``.png``."""
    path = resolve_inside(root, file_path, what=f"frame {index} file_path in {source.name}")
    if path.suffix.lower() not in IMAGE_SUFFIXES and not path.exists():
        path = path.with_name(path.name + ".png")
    return path


def _matrix(frame: dict[str, Any], source: Path, index: int) -> np.ndarray:
    try:
        matrix = np.asarray(frame["transform_matrix"], dtype=np.float64)
    except KeyError:
        raise FormatError(f"{source}: frame {index} has no transform_matrix") from None
    except (TypeError, ValueError):
        raise FormatError(f"{source}: frame {index} transform_matrix is not a numeric matrix") from None
    if matrix.shape not in ((4, 4), (3, 4)):
        raise FormatError(f"{source}: frame {index} transform_matrix has shape {matrix.shape}, expected 4×4")
    if not np.isfinite(matrix).all():
        raise FormatError(f"{source}: frame {index} transform_matrix contains NaN or inf")
    rotation = matrix[:3, :3]
    error = float(np.abs(rotation.T @ rotation - np.eye(3)).max())
    if error > RIGID_TOLERANCE or np.linalg.det(rotation) <= 0:
        raise FormatError(
            f"{source}: frame {index} transform_matrix is not a rigid camera-to-world pose "
            f"(its 3×3 part is not a rotation: |RᵀR − I| = {error:.3g}, det {np.linalg.det(rotation):.3g}); "
            "write poses without scale, shear or mirroring"
        )
    return matrix[:3]


_MALFORMED = (TypeError, ValueError, KeyError, AttributeError, IndexError)
"""What a value of the wrong kind (a list for a number, a string for a list) raises while parsing."""


def _malformed(path: Path, exc: Exception) -> FormatError:
    return FormatError(
        f"{path} is malformed: a value has the wrong type or shape ({type(exc).__name__}: {exc}); "
        "numbers must be numbers and frames a list of objects, as in nerfstudio's transforms.json"
    )


def read_transforms(path: str | os.PathLike[str]) -> TransformsData:
    """Read a nerfstudio / instant-ngp ``transforms.json`` (frames in file order).

    Intrinsics come from each frame, else the top level; ``fl_x`` may be replaced by
    ``camera_angle_x``; missing ``w``/``h`` are read from the image header.

    Raises:
        InputError: the file is missing; FormatError (or PoseError / UnsafePathError): its contents
            are malformed, with the file named.
    """
    path = Path(path)
    try:
        return _read_transforms(path)
    except _MALFORMED as exc:
        raise _malformed(path, exc) from exc


def _read_transforms(path: Path) -> TransformsData:
    data = _load_json(path)
    root = path.parent
    frames = data["frames"]
    n = len(frames)
    c2w = np.zeros((n, 3, 4))
    intr = {k: np.zeros(n) for k in ("w", "h", "fl_x", "fl_y", "cx", "cy")}
    distortion = np.zeros((n, 6))
    image_paths: list[Path] = []
    mask_paths: list[Path | None] = []
    extras: list[dict[str, Any]] = []
    for i, frame in enumerate(frames):
        if not isinstance(frame, dict) or "file_path" not in frame:
            raise FormatError(f"{path}: frame {i} has no file_path")
        image_paths.append(_image_path(root, str(frame["file_path"]), path, i))
        mask = frame.get("mask_path")
        mask_paths.append(
            None if mask is None else resolve_inside(root, str(mask), what=f"frame {i} mask_path in {path.name}")
        )
        c2w[i] = _matrix(frame, path, i)
        get = lambda key: frame.get(key, data.get(key))  # noqa: E731 - per-frame overrides the top level
        w, h = get("w"), get("h")
        if w is None or h is None:
            w, h = read_image_size(image_paths[-1])
        intr["w"][i], intr["h"][i] = float(w), float(h)
        fl_x, fl_y = get("fl_x"), get("fl_y")
        if fl_x is None and get("camera_angle_x") is not None:
            fl_x = focal_from_fov(float(get("camera_angle_x")), float(w))
        if fl_y is None and get("camera_angle_y") is not None:
            fl_y = focal_from_fov(float(get("camera_angle_y")), float(h))
        if fl_x is None and fl_y is None:
            raise FormatError(f"{path}: frame {i} has no focal length (fl_x / fl_y / camera_angle_x)")
        intr["fl_x"][i] = float(fl_x if fl_x is not None else fl_y)
        intr["fl_y"][i] = float(fl_y if fl_y is not None else fl_x)
        intr["cx"][i] = float(get("cx") if get("cx") is not None else float(w) / 2.0)
        intr["cy"][i] = float(get("cy") if get("cy") is not None else float(h) / 2.0)
        distortion[i] = [float(get(k) or 0.0) for k in DISTORTION_KEYS]
        extras.append({k: v for k, v in frame.items() if k not in _FRAME_KEYS})
    camera_model = str(data.get("camera_model", "OPENCV" if np.any(distortion) else "PINHOLE")).upper()
    if camera_model == "SIMPLE_PINHOLE":
        camera_model = "PINHOLE"
    cameras = Cameras(
        c2w, intr["fl_x"], intr["fl_y"], intr["cx"], intr["cy"], intr["w"], intr["h"], distortion, camera_model
    )
    splits = _filename_splits(data, root, image_paths, path)
    metadata = {k: v for k, v in data.items() if k not in _FRAME_KEYS and k != "frames" and k != "camera_model"}
    return TransformsData(
        root=root,
        cameras=cameras,
        image_paths=image_paths,
        mask_paths=mask_paths,
        splits=splits,
        scene_box=_scene_box(data, path),
        metric=bool(data["metric"]) if "metric" in data else None,
        metadata=metadata,
        frame_extras=extras,
        format="nerfstudio",
    )


def _filename_splits(
    data: dict[str, Any], root: Path, image_paths: list[Path], source: Path
) -> dict[str, np.ndarray] | None:
    """nerfstudio's optional ``{split}_filenames`` lists, as frame indices."""
    if not any(f"{s}_filenames" in data for s in SPLITS):
        return None
    by_path = {os.path.normpath(p): i for i, p in enumerate(image_paths)}
    splits: dict[str, np.ndarray] = {}
    for split in SPLITS:
        names = data.get(f"{split}_filenames")
        if names is None:
            continue
        indices = []
        for name in names:
            resolved = os.path.normpath(resolve_inside(root, str(name), what=f"{split}_filenames entry"))
            if resolved not in by_path:
                raise FormatError(f"{source}: {split}_filenames names {name!r}, which is not a frame's file_path")
            indices.append(by_path[resolved])
        splits[split] = np.asarray(indices, dtype=np.int64)
    return splits


def _scene_box(data: dict[str, Any], source: Path) -> np.ndarray | None:
    """The scene box: nerftwin's ``scene_box``, else instant-ngp's ``aabb_scale`` with ``scale``/``offset``.

    instant-ngp maps a world point p to ``p * scale + offset`` (defaults 0.33 and 0.5) and bounds the
    scene by a cube of side ``aabb_scale`` centred on 0.5 in those units.
    """
    if "scene_box" in data:
        box = data["scene_box"]
        try:
            out = np.array([box["min"], box["max"]], dtype=np.float64)
        except (KeyError, TypeError, ValueError):
            raise FormatError(f"{source}: scene_box must be {{'min': [x, y, z], 'max': [x, y, z]}}") from None
        if out.shape != (2, 3) or not (out[0] < out[1]).all():
            raise FormatError(f"{source}: scene_box min must be below max on every axis")
        return out
    if "aabb_scale" in data:
        aabb_scale = float(data["aabb_scale"])
        scale = float(data.get("scale", 0.33))
        offset = np.broadcast_to(np.asarray(data.get("offset", [0.5, 0.5, 0.5]), dtype=np.float64), (3,))
        lo = (0.5 - aabb_scale / 2.0 - offset) / scale
        hi = (0.5 + aabb_scale / 2.0 - offset) / scale
        return np.array([lo, hi])
    return None


def read_blender(root: str | os.PathLike[str]) -> TransformsData:
    """Read a Blender / NeRF-synthetic folder (``transforms_{train,val,test}.json``).

    Frames are concatenated train, val, test; the splits come from the files. The focal length is
    computed from ``camera_angle_x`` and the image width (read from the first image's header); the
    scene box is ``BLENDER_SCENE_BOX`` (the format has none of its own).
    """
    root = Path(root)
    try:
        return _read_blender(root)
    except _MALFORMED as exc:
        raise _malformed(root / "transforms_train.json", exc) from exc


def _read_blender(root: Path) -> TransformsData:
    files = {s: root / f"transforms_{s}.json" for s in SPLITS if (root / f"transforms_{s}.json").is_file()}
    if not files:
        raise InputError(f"{root} has no transforms_train.json / transforms_val.json / transforms_test.json")
    c2w_list: list[np.ndarray] = []
    image_paths: list[Path] = []
    splits: dict[str, np.ndarray] = {}
    angle_x = None
    extras: list[dict[str, Any]] = []
    seen: dict[str, int] = {}
    for split, path in files.items():
        data = _load_json(path, allow_empty=True)
        if "camera_angle_x" not in data:
            raise FormatError(f"{path} has no camera_angle_x")
        angle_x = float(data["camera_angle_x"]) if angle_x is None else angle_x
        members = []
        for i, frame in enumerate(data["frames"]):
            if "file_path" not in frame:
                raise FormatError(f"{path}: frame {i} has no file_path")
            image = _image_path(root, str(frame["file_path"]), path, i)
            matrix = _matrix(frame, path, i)
            key = os.path.normpath(image)
            if key in seen and np.allclose(c2w_list[seen[key]], matrix):
                members.append(seen[key])  # the same view listed in two splits: load it once
                continue
            seen[key] = len(image_paths)
            members.append(len(image_paths))
            image_paths.append(image)
            c2w_list.append(matrix)
            extras.append({k: v for k, v in frame.items() if k not in _FRAME_KEYS})
        splits[split] = np.asarray(members, dtype=np.int64)
    if not image_paths:
        raise FormatError(f"{root}: the Blender transforms files list no frames")
    assert angle_x is not None
    width, height = read_image_size(image_paths[0])
    focal = focal_from_fov(angle_x, width)
    cameras = Cameras(np.stack(c2w_list), focal, focal, width / 2.0, height / 2.0, width, height)
    return TransformsData(
        root=root,
        cameras=cameras,
        image_paths=image_paths,
        mask_paths=[None] * len(image_paths),
        splits=splits,
        scene_box=BLENDER_SCENE_BOX.copy(),
        metadata={"camera_angle_x": angle_x},
        frame_extras=extras,
        format="blender",
    )


def _frame_intrinsics(cameras: Cameras, i: int) -> dict[str, Any]:
    out: dict[str, Any] = {
        "w": int(cameras.width[i]),
        "h": int(cameras.height[i]),
        "fl_x": float(cameras.fx[i]),
        "fl_y": float(cameras.fy[i]),
        "cx": float(cameras.cx[i]),
        "cy": float(cameras.cy[i]),
    }
    if cameras.camera_model != "PINHOLE":
        out.update({k: float(v) for k, v in zip(DISTORTION_KEYS, cameras.distortion[i])})
    return out


def write_transforms(
    path: str | os.PathLike[str],
    cameras: Cameras,
    file_paths: list[str],
    mask_paths: list[str | None] | None = None,
    extra: dict[str, Any] | None = None,
    frame_extras: list[dict[str, Any]] | None = None,
) -> Path:
    """Write nerfstudio's ``transforms.json`` atomically.

    Intrinsics shared by every camera go at the top level, otherwise per frame.

    Args:
        file_paths: (N) image paths relative to the file's folder (forward slashes).
        mask_paths: (N) mask paths relative to the folder, or None per frame.
        extra: further top-level keys (``metric``, ``scene_box``, ``{split}_filenames``, ...).
        frame_extras: (N) further per-frame keys.
    """
    n = len(cameras)
    if len(file_paths) != n:
        raise InputError(f"{len(file_paths)} file paths for {n} cameras")
    per_frame = [_frame_intrinsics(cameras, i) for i in range(n)]
    shared = all(p == per_frame[0] for p in per_frame)
    out: dict[str, Any] = {"camera_model": cameras.camera_model}
    if shared:
        out.update(per_frame[0])
    frames = []
    for i in range(n):
        frame: dict[str, Any] = {"file_path": file_paths[i], "transform_matrix": cameras.c2w[i].tolist()}
        if not shared:
            frame.update(per_frame[i])
        if mask_paths is not None and mask_paths[i] is not None:
            frame["mask_path"] = mask_paths[i]
        if frame_extras is not None:
            frame.update(frame_extras[i])
        frames.append(frame)
    out.update(extra or {})
    out["frames"] = frames
    return write_json_atomic(path, out)


def write_blender(
    root: str | os.PathLike[str], cameras: Cameras, image_paths: list[Path], splits: dict[str, np.ndarray]
) -> list[Path]:
    """Write ``transforms_{train,val,test}.json`` (Blender format) into ``root``, atomically.

    Needs square pixels and a centred principal point, as the format has only ``camera_angle_x``.
    File paths are written without the ``.png`` extension, as in the NeRF-synthetic set.
    """
    if not np.allclose(cameras.fx, cameras.fx[0]) or not np.allclose(cameras.fx, cameras.fy):
        raise InputError("the Blender format needs one shared focal length with square pixels")
    if not (np.allclose(cameras.cx, cameras.width / 2.0) and np.allclose(cameras.cy, cameras.height / 2.0)):
        raise InputError("the Blender format needs the principal point at the image centre")
    angle_x = float(2.0 * np.arctan(0.5 * cameras.width[0] / cameras.fx[0]))
    written = []
    for split in SPLITS:
        indices = splits.get(split, np.zeros(0, dtype=np.int64))
        frames = []
        for i in indices:
            rel = relative_to_root(root, image_paths[int(i)])
            if rel.lower().endswith(".png"):
                rel = rel[:-4]
            frames.append({"file_path": "./" + rel, "transform_matrix": cameras.c2w[int(i)].tolist()})
        written.append(
            write_json_atomic(Path(root) / f"transforms_{split}.json", {"camera_angle_x": angle_x, "frames": frames})
        )
    return written
