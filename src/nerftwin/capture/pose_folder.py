"""Turn a data folder of frames into a posed data set.

``DATA/images/`` (+ ``DATA/frames.json`` for a video) → ``DATA/transforms.json`` (nerfstudio),
``DATA/sparse_pc.ply`` and ``DATA/sparse/0`` (the COLMAP model, in COLMAP's own frame), with
unregistered frames marked in ``frames.json``. Known poses come from a CSV, or calibrated cameras
from a Middlebury multi-view-stereo file, instead; metric scale is applied afterwards by
``rescale_dataset``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from nerftwin.cameras import Cameras, focal_from_fov
from nerftwin.capture.focal import check_given_focal
from nerftwin.capture.pose_math import (
    PoseTable,
    apply_transform,
    convert_convention,
    opencv_w2c_to_opengl_c2w,
    orient_and_centre,
    read_middlebury_par,
    read_pose_csv,
    relative_poses,
    scale_transform,
    transform_points,
)
from nerftwin.capture.precision import split_half
from nerftwin.capture.repair import RepairResult, repair_reconstruction
from nerftwin.capture.sfm import (
    SfmConfig,
    SfmResult,
    check_config,
    read_two_view_pairs,
    remove_tree,
    run_sfm,
    temporary_work_dir,
)
from nerftwin.capture.verify import Verification, VerifyConfig, verify_reconstruction
from nerftwin.errors import DatasetError, FormatError, InputError, NerftwinError, PoseError
from nerftwin.io.atomic import atomic_path, write_json_atomic
from nerftwin.io.colmap import ColmapModel, copy_model, read_colmap_model
from nerftwin.io.images import IMAGE_SUFFIXES, read_image_size
from nerftwin.io.jsonfile import read_frames_document
from nerftwin.io.paths import resolve_inside
from nerftwin.io.ply import PointCloud, read_ply, write_ply
from nerftwin.io.transforms import write_transforms

NOT_REGISTERED = "not registered"
"""frames.json ``reason`` of a frame that structure from motion could not place."""


@dataclass
class PoseReport:
    """What a posing run did.

    Attributes:
        transforms: the transforms.json written.
        n_images: frames given.
        n_registered: frames with a pose.
        unregistered: file paths (relative to the data folder) of frames without a pose.
        method: "colmap", "csv" or "middlebury".
        warnings: human-readable warnings (e.g. few registered frames).
        sfm: the structure-from-motion result, when SfM ran.
        details: the ``nerftwin_poses`` block written into transforms.json.
        verification: the checks and the verdict (also in ``details``: verdict, reasons, checks).
        repair: the reconstruction attempts, when SfM ran (also in ``details["repair"]``).
    """

    transforms: Path
    n_images: int
    n_registered: int
    unregistered: list[str]
    method: str
    warnings: list[str] = field(default_factory=list)
    sfm: SfmResult | None = None
    details: dict[str, Any] = field(default_factory=dict)
    verification: Verification | None = None
    repair: RepairResult | None = None

    @property
    def registered_fraction(self) -> float:
        return self.n_registered / max(self.n_images, 1)


# ---------------------------------------------------------------------------------- the frames
def read_frames_json(data: Path) -> dict[str, Any] | None:
    """``DATA/frames.json`` (issue 3's layout) or None when absent."""
    path = data / "frames.json"
    if not path.is_file():
        return None
    meta = read_frames_document(path)
    for i, frame in enumerate(meta["frames"]):
        if not isinstance(frame, dict) or "file" not in frame:
            raise FormatError(f"{path}: frame {i} has no 'file'")
    return meta


def list_frames(data: Path) -> tuple[list[str], bool]:
    """The frames to pose, as paths relative to ``data`` under ``images/``, and whether they are a video.

    With ``frames.json``, its kept frames (and those marked "not registered" by an earlier run) in
    its order, a video when its ``kind`` is "video" (or, without ``kind``, when frames carry a
    ``video_frame``); else every image in ``images/``, sorted by name, as photos.
    """
    images_dir = data / "images"
    meta = read_frames_json(data)
    if meta is not None:
        images_abs = Path(os.path.normpath(os.path.abspath(images_dir)))
        files = []
        for frame in meta["frames"]:
            if frame.get("kept", True) or frame.get("reason") == NOT_REGISTERED:
                rel = Path(str(frame["file"])).as_posix()
                path = resolve_inside(data, rel, what="frames.json file")
                if not path.is_file():
                    raise DatasetError(f"frames.json lists {rel}, which does not exist in {data}")
                if path.parent != images_abs:
                    raise DatasetError(f"frames.json lists {rel}; frames must be in {images_dir}")
                files.append(rel)
        kind = meta.get("kind")
        is_video = (
            kind == "video" if kind is not None else any(f.get("video_frame") is not None for f in meta["frames"])
        )
        return files, is_video
    if not images_dir.is_dir():
        raise InputError(
            f"{data} has no images/ folder; put the photos in {images_dir} "
            "(or extract video frames with `nerftwin frames`)"
        )
    files = sorted(
        f"images/{p.name}" for p in images_dir.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES
    )
    return files, False


def check_images(data: Path, files: list[str]) -> tuple[int, int]:
    """Decode every image; all must be readable and of one size (one shared camera).

    Returns:
        (width, height).

    Raises:
        FormatError: an image is corrupt (named); DatasetError: sizes differ.
    """
    import cv2

    size = None
    first = None
    for rel in files:
        path = data / rel
        image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if image is None or image.size == 0:
            raise FormatError(f"{path} is not a readable image (corrupt or truncated); delete it or re-extract it")
        this = (int(image.shape[1]), int(image.shape[0]))
        if size is None:
            size, first = this, rel
        elif this != size:
            raise DatasetError(
                f"{rel} is {this[0]}×{this[1]} but {first} is {size[0]}×{size[1]}; "
                "one shared camera needs images of one size"
            )
    assert size is not None
    return size


def update_frames_json(data: Path, registered: set[str]) -> list[str]:
    """Mark frames without a pose ``kept: false, reason: "not registered"`` (atomically); return them.

    Frames an earlier run marked so and that now have a pose are kept again.
    """
    meta = read_frames_json(data)
    if meta is None:
        return []
    unregistered = []
    for frame in meta["frames"]:
        candidate = frame.get("kept", True) or frame.get("reason") == NOT_REGISTERED
        if not candidate:
            continue
        rel = Path(str(frame["file"])).as_posix()
        if rel in registered:
            frame["kept"] = True
            frame["reason"] = None
        else:
            frame["kept"] = False
            frame["reason"] = NOT_REGISTERED
            unregistered.append(rel)
    write_json_atomic(data / "frames.json", meta)
    return unregistered


def _mask_path(data: Path, rel: str) -> str | None:
    """``masks/<stem>.png`` when a mask for the frame exists."""
    mask = data / "masks" / (Path(rel).stem + ".png")
    return f"masks/{mask.name}" if mask.is_file() else None


# ----------------------------------------------------------------------------- COLMAP → dataset
def model_to_dataset(
    data: Path, model: ColmapModel, files: list[str] | None, details: dict[str, Any]
) -> tuple[Path, list[str], dict[str, Any]]:
    """Write transforms.json and sparse_pc.ply from a COLMAP model (oriented z up, centred).

    Args:
        files: the frames given to SfM (relative to ``data``), or None to take the model's images.
        details: the ``nerftwin_poses`` block (registration counts are added).

    Returns:
        The transforms.json path, the frames without a pose and the ``nerftwin_poses`` block written.
    """
    order, rel_paths, unregistered = registered_frames(data, model, files)
    sel = np.asarray(order, dtype=np.int64)
    c2w = opencv_w2c_to_opengl_c2w(model.w2c[sel])
    transform = orient_and_centre(c2w)
    cameras = _model_cameras(model, sel, apply_transform(transform, c2w))
    points = transform_points(transform, model.points_xyz)
    cloud = PointCloud(
        points,
        model.points_rgb,
        extra={
            "error": model.points_error.astype(np.float32),
            "track_length": model.points_track_length.astype(np.int32),
        },
    )
    details = {
        **details,
        "n_images": len(files) if files is not None else len(model),
        "n_registered": len(order),
        "n_points": len(points),
        "mean_reprojection_error_px": model.mean_reprojection_error,
        "colmap_camera_model": model.colmap_camera_model,
    }
    extra = {
        "metric": False,
        "applied_transform": transform[:3].tolist(),
        "ply_file_path": "sparse_pc.ply",
        "nerftwin_poses": details,
    }
    write_ply(data / "sparse_pc.ply", cloud)
    if (data / "frames.json").is_file():
        unregistered = update_frames_json(data, set(rel_paths))
    masks = [_mask_path(data, r) for r in rel_paths]
    path = write_transforms(
        data / "transforms.json",
        cameras,
        rel_paths,
        mask_paths=masks,
        extra=extra,
        frame_extras=[{"colmap_im_id": int(model.image_ids[i])} for i in order],
    )
    return path, unregistered, details


def _model_cameras(model: ColmapModel, sel: np.ndarray, c2w: np.ndarray) -> Cameras:
    """The model's cameras ``sel`` (M,) with their fitted intrinsics, posed at ``c2w`` (M, 4, 4)."""
    return Cameras(
        c2w,
        model.fx[sel],
        model.fy[sel],
        model.cx[sel],
        model.cy[sel],
        model.width[sel],
        model.height[sel],
        model.distortion[sel],
        model.camera_model,
    )


def registered_frames(
    data: Path, model: ColmapModel, files: list[str] | None
) -> tuple[list[int], list[str], list[str]]:
    """The model's images in frame order: (their indices in the model, their paths relative to ``data``, the
    frames of ``files`` without a pose); ``files`` None takes the model's own order."""
    by_name = {}
    for i, name in enumerate(model.names):
        rel = f"images/{name}"
        resolve_inside(data / "images", name, what=f"COLMAP image name in {model.path}")  # refuse ../, absolute names
        if not (data / rel).is_file():
            if resolve_inside(data, name, what=f"COLMAP image name in {model.path}").is_file():
                rel = Path(name).as_posix()
            else:
                raise DatasetError(
                    f"the COLMAP model registers {name}, which is neither {data / 'images' / name} nor {data / name}"
                )
        by_name[rel] = i
    order = [by_name[f] for f in files if f in by_name] if files is not None else list(range(len(model)))
    rels = {i: rel for rel, i in by_name.items()}
    rel_paths = [rels[i] for i in order]
    unregistered = [f for f in files if f not in by_name] if files is not None else []
    return order, rel_paths, unregistered


def verify_model(
    data: Path,
    model: ColmapModel,
    files: list[str] | None,
    is_video: bool,
    config: VerifyConfig,
    database: Path | None = None,
) -> Verification:
    """Verify a COLMAP model (:mod:`nerftwin.capture.verify`) in the frame order transforms.json will have.

    Args:
        files: the frames given to SfM in filming (or name) order, or None for the model's own order.
        is_video: the frames are a video's (the path checks apply).
        database: the COLMAP database the model was mapped from (the loop check), or None.
    """
    start = time.perf_counter()
    order, rel_paths, _ = registered_frames(data, model, files)
    sel = np.asarray(order, dtype=np.int64)
    c2w = opencv_w2c_to_opengl_c2w(model.w2c[sel])
    where = {f: k for k, f in enumerate(files)} if files is not None else {}
    positions = np.array([where[r] for r in rel_paths]) if files is not None else np.arange(len(order))
    remap = np.full(len(model), -1, dtype=np.int64)
    remap[sel] = np.arange(len(sel))
    observations = model.observations[remap[model.observations[:, 0]] >= 0]
    observations = np.stack([remap[observations[:, 0]], observations[:, 1]], axis=1)
    pairs = None
    if database is not None and Path(database).is_file():
        window = config.window if is_video else 0  # photos have no sequence: every matched pair is checked
        pairs = read_two_view_pairs(database, model.path, [model.names[i] for i in order], positions, window)
    verification = verify_reconstruction(
        c2w,
        rel_paths,
        config,
        is_video=is_video,
        positions=positions,
        points=model.points_xyz,
        observations=observations,
        pairs=pairs,
        n_images=len(files) if files is not None else None,
        lens=_model_cameras(model, sel, c2w),
        precision=split_half(model.path),
    )
    verification.seconds = time.perf_counter() - start
    return verification


def _video_positions(data: Path, rel_paths: list[str]) -> np.ndarray | None:
    """(N,) places of known-pose images in their video when frames.json says they are a video's frames; else None."""
    if not (data / "frames.json").is_file():
        return None
    try:
        files, is_video = list_frames(data)
    except NerftwinError:
        return None
    where = {f: k for k, f in enumerate(files)}
    if is_video and all(r in where for r in rel_paths):
        return np.array([where[r] for r in rel_paths])
    return None


def pose_with_sfm(
    data: str | os.PathLike[str],
    config: SfmConfig,
    on_step: Callable[[str], None] | None = None,
    on_registered: Callable[[int], None] | None = None,
    verify: VerifyConfig | None = None,
    accept_suspect: bool = False,
    on_progress: Callable[[int, int], None] | None = None,
    focal_px: float | None = None,
    fov_deg: float | None = None,
) -> PoseReport:
    """Run COLMAP on ``DATA/images``, verify the model and write the posed data set (see the module docstring).

    The database and the chosen model replace ``DATA/sparse/`` only when the run succeeds and the
    model verifies (:mod:`nerftwin.capture.verify`; its sequence window is ``config.overlap``). A
    model that does not is repaired (:mod:`nerftwin.capture.repair`): the first attempt that
    verifies is kept, verdict ``repaired``; every attempt is recorded in ``nerftwin_poses.repair``.

    Args:
        verify: the verification's thresholds (default ``VerifyConfig()``).
        accept_suspect: write a model that does not verify, with verdict ``suspect``.
        on_progress: (done, total) of the running extraction or matching (``run_sfm``).
        focal_px, fov_deg: the camera's known focal length (pixels) or horizontal field of view (``run_sfm``).

    Raises:
        PoseVerificationError: no attempt's model verified and ``accept_suspect`` is off; the message
            names every attempt; nothing is written.
    """
    data = Path(data)
    check_config(config)
    check_given_focal(focal_px, fov_deg)
    verify = dataclasses.replace(verify or VerifyConfig(), window=config.overlap)
    verify.validate()
    files, is_video = list_frames(data)
    if len(files) < 3:
        raise InputError(
            f"{data / 'images'} holds {len(files)} usable image(s); "
            "structure from motion needs at least 3 overlapping images"
        )
    check_images(data, files)
    work = temporary_work_dir(data)
    try:
        names = [Path(f).name for f in files]
        result = run_sfm(
            data / "images",
            names,
            work,
            config,
            is_video=is_video,
            on_step=on_step,
            on_registered=on_registered,
            on_progress=on_progress,
            focal_px=focal_px,
            fov_deg=fov_deg,
        )
        verification: Verification | None = None
        if result.model_path is not None:  # else the first mapping made no model: the repair maps again
            model = read_colmap_model(result.model_path)
            verification = verify_model(data, model, files, is_video, verify, database=result.database_path)

        def check(model_path: Path, database_path: Path) -> Verification:
            return verify_model(data, read_colmap_model(model_path), files, is_video, verify, database=database_path)

        repair = repair_reconstruction(
            data / "images",
            work,
            config,
            result,
            verification,
            check,
            on_attempt=(lambda name: on_step(f"repair: {name}")) if on_step else None,
        )
        kept = repair.kept
        assert kept.verification is not None and kept.model_path is not None and kept.database_path is not None
        if kept is not repair.attempts[0]:
            model = read_colmap_model(kept.model_path)
            result.model_path, result.database_path = kept.model_path, kept.database_path
            result.model_sizes, result.mapper = kept.model_sizes, kept.mapper
        verification = kept.verification
        tried = None if repair.verified or len(repair.attempts) == 1 else [a.phrase() for a in repair.attempts]
        verification.require(accept_suspect, tried=tried)  # before anything replaces DATA/sparse
        staged = work / "staged"
        staged.mkdir()
        shutil.move(str(result.model_path), str(staged / "0"))
        shutil.move(str(result.database_path), str(staged / "database.db"))
        _replace_dir(staged, data / "sparse")
        result.model_path = data / "sparse" / "0"
        result.database_path = data / "sparse" / "database.db"
        model.path = result.model_path
    finally:
        remove_tree(work)
    details = {
        "method": "colmap",
        "matcher": result.matcher,
        "camera_model": config.camera_model.upper(),
        "max_features": config.max_features,
        "device": result.device,
        "model_sizes": result.model_sizes,
        "median_features": result.median_features,
        "sift_peak_threshold": result.peak_threshold,
        "focal_start": None if result.focal_start is None else result.focal_start.to_json(),
        "mapper": result.mapper,
        "repair": repair.to_json(),
        "timings_s": {
            k: round(v, 3)
            for k, v in {**result.timings, "verify": verification.seconds, "repair": repair.seconds()}.items()
        },
    }
    path, unregistered, details = model_to_dataset(data, model, files, {**details, **verification.to_json()})
    report = PoseReport(
        path,
        len(files),
        len(files) - len(unregistered),
        unregistered,
        "colmap",
        sfm=result,
        details=details,
        verification=verification,
        repair=repair,
    )
    _warn_registration(report)
    _warn_verification(report)
    return report


def pose_from_model(
    data: str | os.PathLike[str],
    colmap_model: str | os.PathLike[str],
    verify: VerifyConfig | None = None,
    accept_suspect: bool = False,
) -> PoseReport:
    """Reuse an existing COLMAP model (binary or text; the largest under a ``sparse/`` folder), verified first.

    A model from outside ``DATA/sparse/`` is copied (binary) into ``DATA/sparse/0``; one already
    inside it is left where it is. The loop check reads ``database.db`` beside the model when
    there is one; the path checks apply when ``DATA/frames.json`` lists a video's frames.

    Raises:
        PoseVerificationError: the model did not verify and ``accept_suspect`` is off; nothing is written.
    """
    data = Path(data)
    verify = verify or VerifyConfig()
    verify.validate()
    model = read_colmap_model(colmap_model)
    try:
        files: list[str] | None
        files, is_video = list_frames(data)
    except InputError:
        files, is_video = None, False
    known = {f"images/{n}" for n in model.names} | set(model.names)
    if files is not None and not any(f in known for f in files):
        files, is_video = None, False  # the model names its images differently: take the model's own list
    database = model.path.parent / "database.db"
    verification = verify_model(data, model, files, is_video, verify, database=database if database.is_file() else None)
    verification.require(accept_suspect)
    sparse = (data / "sparse").resolve()
    if sparse not in model.path.resolve().parents:
        copy_model(model.path, data / "sparse" / "0")
    details = {
        "method": "colmap",
        "source_model": str(colmap_model),
        "model_sizes": [len(model)],
        "timings_s": {"verify": round(verification.seconds, 3)},
        **verification.to_json(),
    }
    path, unregistered, details = model_to_dataset(data, model, files, details)
    n_images = len(files) if files is not None else len(model)
    report = PoseReport(
        path, n_images, n_images - len(unregistered), unregistered, "colmap", details=details, verification=verification
    )
    _warn_registration(report)
    _warn_verification(report)
    return report


def _warn_verification(report: PoseReport) -> None:
    """A warning per failed check of a model kept with ``accept_suspect``."""
    verification = report.verification
    if report.repair is not None and report.repair.repaired:
        first = report.repair.attempts[0]
        report.warnings.append(
            f"the first reconstruction did not verify ({', '.join(first.failed_checks)}); "
            f"kept repair attempt {report.repair.kept.name}, which does "
            f"({len(report.repair.attempts)} attempts: nerftwin_poses.repair)"
        )
    if verification is not None and verification.verdict not in ("ok", "repaired"):
        kept = " (kept with --accept-suspect)" if verification.accepted else ""
        failed = len(verification.failed_checks)
        report.warnings.append(
            f"poses verdict {verification.verdict}{kept}: {failed} check(s) failed; "
            "the twin may be wrong where they point"
        )
        report.warnings.extend(f"check {line}" for line in (c.line() for c in verification.failed_checks))


def _warn_registration(report: PoseReport) -> None:
    """Advice when the ``registration`` check failed (the model was kept with ``--accept-suspect``)."""
    failed = [c.name for c in report.verification.failed_checks] if report.verification else []
    if "registration" in failed:
        report.warnings.append(
            f"only {report.n_registered} of {report.n_images} frames "
            f"({100 * report.registered_fraction:.0f} %) registered; "
            "the twin will cover part of the scene. Try --matcher exhaustive or more --max-features"
        )


def _replace_dir(source: Path, target: Path) -> None:
    """Move folder ``source`` to ``target``, replacing an existing ``target`` with two renames."""
    if target.exists():
        old = target.with_name(f".{target.name}.old")
        if old.exists():
            shutil.rmtree(old)
        target.rename(old)
        source.rename(target)
        shutil.rmtree(old, ignore_errors=True)
    else:
        source.rename(target)


# ------------------------------------------------------------------------------- known poses
def pose_from_csv(
    data: str | os.PathLike[str],
    csv_path: str | os.PathLike[str],
    convention: str = "opencv",
    target_csv: str | os.PathLike[str] | None = None,
    focal_px: float | None = None,
    fov_deg: float | None = None,
    accept_suspect: bool = False,
    triangulate: bool = True,
    sfm: SfmConfig | None = None,
) -> PoseReport:
    """Write transforms.json from known camera poses (robot arm, phone tracking, motion capture).

    Of the verification's checks only the path checks apply, when ``DATA/frames.json`` lists a
    video's frames (``accept_suspect`` keeps poses that fail them); the others are recorded as
    skipped (no sparse points, no matches).

    Args:
        csv_path: rows ``file, tx, ty, tz, qx, qy, qz, qw`` (camera-to-world, metres); ``file`` is
            relative to ``data`` or to ``data/images``. Optional ``fl_x, fl_y, cx, cy`` columns.
        convention: the camera axes of the CSV poses ("opencv", "opengl" or "ros").
        target_csv: the target's world poses for the same files: the poses written are then
            relative to the target, M_c→t = M_t→w⁻¹ · M_c→w.
        focal_px: focal length in pixels when the CSV has no intrinsics columns.
        fov_deg: horizontal field of view in degrees, instead of ``focal_px``.
        triangulate: also triangulate sparse points with the poses held fixed (DATA/sparse_pc.ply; features
            and matches as ``sfm`` says), the evidence the trainer bounds the scene by.
    """
    data = Path(data)
    csv_path = Path(csv_path)
    table = read_pose_csv(csv_path)
    rel_paths, size = _known_images(data, table, csv_path, DatasetError)
    if table.intrinsics is not None:
        fx, fy, cx, cy = table.intrinsics.T
    else:
        if (focal_px is None) == (fov_deg is None):
            raise InputError(
                f"{csv_path.name} has no fl_x, fl_y, cx, cy columns: "
                "give the focal length with --focal-px or --fov-deg (one of them)"
            )
        if focal_px is not None:
            if focal_px <= 0:
                raise InputError(f"--focal-px must be positive, got {focal_px}")
            fx = np.full(len(size), float(focal_px))
        else:
            if not 0.0 < float(fov_deg) < 180.0:
                raise InputError(
                    f"--fov-deg must be between 0 and 180 degrees (horizontal field of view), got {fov_deg}"
                )
            fx = np.array([focal_from_fov(np.deg2rad(float(fov_deg)), w) for w in size[:, 0]])
        fy = fx.copy()
        cx, cy = size[:, 0] / 2.0, size[:, 1] / 2.0
    c2w = convert_convention(table.c2w, convention, "opengl")
    details: dict[str, Any] = {"method": "csv", "source": csv_path.name, "convention": convention, "relative_to": None}
    if target_csv is not None:
        target_csv = Path(target_csv)
        target = read_pose_csv(target_csv)
        index = {name: k for k, name in enumerate(target.files)}
        missing = [(n, line) for n, line in zip(table.files, table.lines) if n not in index]
        if missing:
            name, line = missing[0]
            raise DatasetError(
                f"{target_csv} has no pose for {name} ({csv_path.name} line {line}); "
                "the target CSV needs a row per camera row"
            )
        target_c2w = target.c2w[[index[n] for n in table.files]]
        c2w = relative_poses(c2w, target_c2w)
        details["relative_to"] = target_csv.name
    cameras = Cameras(c2w, fx, fy, cx, cy, size[:, 0].astype(np.int64), size[:, 1].astype(np.int64))
    return _write_known_poses(data, cameras, rel_paths, details, accept_suspect, triangulate, sfm)


def pose_from_middlebury(
    data: str | os.PathLike[str],
    par_path: str | os.PathLike[str],
    accept_suspect: bool = False,
    triangulate: bool = True,
    sfm: SfmConfig | None = None,
) -> PoseReport:
    """Write transforms.json from calibrated cameras in a Middlebury multi-view-stereo file (``*_par.txt``).

    The cameras are written as the file gives them (its world frame and units, ``metric: true``),
    camera-to-world in OpenGL axes; intrinsics go per frame when they differ between images.
    Verified, and triangulated (``triangulate``, ``sfm``), as known poses are (:func:`pose_from_csv`).

    Args:
        par_path: lines ``name k11 … k33 r11 … r33 t1 t2 t3``
            (:func:`~nerftwin.capture.pose_math.read_middlebury_par`); ``name`` is relative to ``data``
            or to ``data/images``.

    Raises:
        InputError (FormatError, UnsafePathError): the file is malformed, names an image that is
            not in ``data`` (or a path outside it), or a principal point outside its image;
            the message names the file and the line.
    """
    data = Path(data)
    par_path = Path(par_path)
    table = read_middlebury_par(par_path)
    rel_paths, size = _known_images(data, table, par_path, InputError, what=f"{par_path}:{{line}}: image name")
    assert table.intrinsics is not None
    fx, fy, cx, cy = table.intrinsics.T
    outside = (cx <= 0) | (cx >= size[:, 0]) | (cy <= 0) | (cy >= size[:, 1])
    if outside.any():
        k = int(np.flatnonzero(outside)[0])
        raise InputError(
            f"{par_path}:{table.lines[k]}: principal point ({cx[k]:g}, {cy[k]:g}) lies outside the "
            f"{size[k, 0]:.0f}×{size[k, 1]:.0f} image {rel_paths[k]}; "
            "were the images resized after calibration?"
        )
    c2w = convert_convention(table.c2w, "opencv", "opengl")
    cameras = Cameras(c2w, fx, fy, cx, cy, size[:, 0].astype(np.int64), size[:, 1].astype(np.int64))
    details: dict[str, Any] = {"method": "middlebury", "source": par_path.name, "convention": "opencv"}
    return _write_known_poses(data, cameras, rel_paths, details, accept_suspect, triangulate, sfm)


def _known_images(
    data: Path, table: PoseTable, source: Path, error: type[Exception], what: str = "CSV file name"
) -> tuple[list[str], np.ndarray]:
    """Image paths (relative to ``data``) and (N, 2) float sizes (w, h) of a pose file's rows.

    ``what`` names an image name in messages; ``{line}`` in it becomes the row's line number.

    Raises:
        ``error``: an image is in neither ``data`` nor ``data/images`` (file and line named);
        UnsafePathError: a name escapes ``data``.
    """
    rel_paths = []
    sizes = []
    for name, line in zip(table.files, table.lines):
        rel = _resolve_image(data, name, what.replace("{line}", str(line)))
        if rel is None:
            raise error(f"{source}:{line}: image {name} is neither in {data} nor in {data / 'images'}")
        rel_paths.append(rel)
        sizes.append(read_image_size(data / rel))
    return rel_paths, np.array(sizes, dtype=np.float64)


def _write_known_poses(
    data: Path,
    cameras: Cameras,
    rel_paths: list[str],
    details: dict[str, Any],
    accept_suspect: bool = False,
    triangulate: bool = True,
    sfm: SfmConfig | None = None,
) -> PoseReport:
    """Verify known poses (the checks that apply), triangulate their sparse points (``triangulate``), write
    transforms.json (as given, ``metric: true``; ``ply_file_path`` when points were made) and report it."""
    positions = _video_positions(data, rel_paths)  # only a video's frames have a path to check, and match in order
    is_video = positions is not None
    verification = verify_reconstruction(
        cameras.c2w, rel_paths, VerifyConfig(), is_video=is_video, positions=positions
    ).require(accept_suspect)
    details.update({"n_images": len(rel_paths), "n_registered": len(rel_paths), **verification.to_json()})
    extra = {"metric": True, "applied_transform": np.eye(4)[:3].tolist(), "nerftwin_poses": details}
    if triangulate:
        extra.update(_known_sparse_points(data, cameras, rel_paths, details, sfm, is_video))
    masks = [_mask_path(data, r) for r in rel_paths]
    path = write_transforms(data / "transforms.json", cameras, rel_paths, mask_paths=masks, extra=extra)
    report = PoseReport(
        path, len(rel_paths), len(rel_paths), [], details["method"], details=details, verification=verification
    )
    _warn_verification(report)
    return report


def _known_sparse_points(
    data: Path, cameras: Cameras, rel_paths: list[str], details: dict[str, Any], sfm: SfmConfig | None, is_video: bool
) -> dict[str, Any]:
    """Triangulate sparse points for known cameras into DATA/sparse_pc.ply (``capture.triangulation``), noting the
    outcome in ``details["sparse_points"]``; returns the transforms.json keys that point to them (none if none)."""
    from nerftwin.capture.triangulation import triangulate_known_cameras

    try:
        points = triangulate_known_cameras(data, cameras, rel_paths, sfm, is_video=is_video)
    except (PoseError, ValueError) as exc:  # textureless images, or a lens COLMAP cannot hold: poses stand alone
        details["sparse_points"] = {"n_points": 0, "reason": str(exc)}
        return {}
    if points is None:
        details["sparse_points"] = {"n_points": 0, "reason": "too few points triangulated (matches did not hold)"}
        return {}
    extra = {"error": points.error.astype(np.float32), "track_length": points.track_length.astype(np.int32)}
    write_ply(data / "sparse_pc.ply", PointCloud(points.xyz.astype(np.float32), points.rgb, extra=extra))
    details["sparse_points"] = {
        "n_points": len(points.xyz),
        "seconds": round(points.seconds, 2),
        "median_reprojection_error_px": round(float(np.median(points.error)), 4),
    }
    return {"ply_file_path": "sparse_pc.ply"}


def _resolve_image(data: Path, name: str, what: str = "CSV file name") -> str | None:
    for rel in (Path(name).as_posix(), f"images/{Path(name).as_posix()}"):
        path = resolve_inside(data, rel, what=what)
        if path.is_file():
            return rel
    return None


# ------------------------------------------------------------------------------------- scale
def rescale_dataset(data: str | os.PathLike[str], factor: float, info: dict[str, Any]) -> Path:
    """Scale a posed data set about its world origin so that its units become metres.

    Camera positions, ``scene_box``, ``applied_transform`` and the sparse point cloud are scaled;
    ``metric`` becomes true and ``nerftwin_scale`` records how (``info`` plus the factor). Every
    file is written atomically, the point cloud before transforms.json.

    Returns:
        The transforms.json path.
    """
    data = Path(data)
    path = data / "transforms.json" if data.is_dir() else data
    root = path.parent
    if not path.is_file():
        raise InputError(f"{path} not found; run `nerftwin poses` first")
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise FormatError(f"{path} is not valid JSON ({exc})") from exc
    if not isinstance(meta.get("frames"), list) or not meta["frames"]:
        raise FormatError(f"{path} lists no frames")
    scale = scale_transform(factor)
    for frame in meta["frames"]:
        matrix = np.asarray(frame["transform_matrix"], dtype=np.float64)
        matrix[:3, 3] *= factor
        frame["transform_matrix"] = matrix.tolist()
    applied = np.eye(4)
    if "applied_transform" in meta:
        applied[:3] = np.asarray(meta["applied_transform"], dtype=np.float64)[:3]
    meta["applied_transform"] = (scale @ applied)[:3].tolist()
    if "scene_box" in meta:
        meta["scene_box"] = {k: (np.asarray(meta["scene_box"][k]) * factor).tolist() for k in ("min", "max")}
    previous = meta.get("nerftwin_scale", {}).get("total_factor", 1.0)
    meta["nerftwin_scale"] = {**info, "factor": factor, "total_factor": previous * factor}
    meta["metric"] = True
    ply_rel = meta.get("ply_file_path")
    ply_path = resolve_inside(root, str(ply_rel), what="ply_file_path") if ply_rel else None
    with contextlib.ExitStack() as stack:
        if ply_path is not None and ply_path.is_file():
            cloud = read_ply(ply_path)
            cloud.xyz = (cloud.xyz.astype(np.float64) * factor).astype(np.float32)
            write_ply(stack.enter_context(atomic_path(ply_path)), cloud)
        # transforms.json is renamed into place first (inner context), then the point cloud
        with atomic_path(path) as tmp:
            tmp.write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")
    return path


def camera_index(names: list[str], key: str) -> int:
    """Index of a camera given as a number or a file name (relative path or bare name)."""
    try:
        return int(key)
    except ValueError:
        pass
    for i, name in enumerate(names):
        if name == key or Path(name).name == key or Path(name).stem == key:
            return i
    raise InputError(
        f"no frame called {key!r}; give a frame index (0..{len(names) - 1}) or a file name from transforms.json"
    )
