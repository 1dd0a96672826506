"""The stages of ``nerftwin run``: each calls the library function of its own command.

Every stage is a ``Stage``: its name, the stages it depends on (their keys enter its own key), the
settings it builds (the configs of the library functions it calls: their hash enters its key, and its
function works from the same ones), the outputs it leaves (relative to the run folder) and the function
that does the work. The runner (``pipeline.runner``) decides what to run; the stages only do their job.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from nerftwin.errors import InputError
from nerftwin.pipeline.config import RunConfig

Progress = Callable[[int | None, int | None, str], None]
"""(done, total, description) of the running stage; None for unknown."""

RUN_FOLDER = "run"
OBJECTS_FOLDER = "objects"
METRIC_EPS = 0.02
"""DBSCAN radius and recovery radius in metres (000's 0.02 m)."""
RELATIVE_EPS = 0.012
"""Without metric poses: DBSCAN radius as a fraction of the scene box diagonal."""


@dataclass
class RunContext:
    """What every stage of one run sees."""

    input: Path
    """What the user gave: a video, a folder of photos, or a posed data set."""
    out: Path
    """The run folder."""
    kind: str
    """video, photos or posed."""
    data: Path
    """The posed data folder (OUT for videos and photos; the input folder for posed data sets)."""
    transforms: Path
    """Its transforms file."""
    config: RunConfig
    progress: Progress = lambda done, total, text: None  # noqa: E731
    warn: Callable[[str], None] = lambda message: None  # noqa: E731
    results: dict[str, dict[str, Any]] = field(default_factory=dict)
    """Summaries of the stages run or skipped so far (by name)."""
    resume: set[str] = field(default_factory=set)
    """Stages to continue from their own partial outputs (an interrupted training)."""


@dataclass
class StageResult:
    """What a stage leaves: its outputs (relative to OUT) and a JSON-able summary."""

    outputs: list[str]
    summary: dict[str, Any]


@dataclass
class Stage:
    name: str
    """Stage name (one of ``STAGES``), as in ``--from`` / ``--until`` and manifest.json."""
    depends: tuple[str, ...]
    """Stages whose keys enter this stage's key (those that ran in this run)."""
    settings: Callable[[RunContext], Any]
    """The configs this stage builds from the run's options (a dataclass, or a dict of them and plain values): the
    stage's function works from exactly these, and their hash (``plain_settings``) enters its key."""
    enabled: Callable[[RunContext], bool]
    run: Callable[[RunContext], StageResult]
    external: Callable[[RunContext], list[Path]] = lambda ctx: []  # noqa: E731
    """Files from outside the run's stages whose content enters the key (the user's input)."""
    budget: Callable[[RunContext], dict[str, Any]] = lambda ctx: {}  # noqa: E731
    """Options that bound how much work the stage does (training steps and seconds): another budget
    re-runs the stage, continuing its earlier work, and the later stages after it."""


# ------------------------------------------------------------------------------------------ frames
def plain_settings(value: Any) -> Any:
    """Settings as plain JSON values: dataclasses as dicts of their fields, tuples as lists, paths as strings."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: plain_settings(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        return {str(k): plain_settings(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain_settings(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    return value


def _frames_config(ctx: RunContext):  # noqa: ANN202 - a FramesConfig
    from nerftwin.capture.frames import FramesConfig

    c = ctx.config
    return FramesConfig(num_frames=c.num_frames, max_size=c.max_size, drop_misaligned=c.drop_misaligned)


def _frames(ctx: RunContext) -> StageResult:
    from nerftwin.capture.frames import extract_frames

    images = ctx.out / "images"
    if images.is_dir():
        shutil.rmtree(images)  # a rerun with other options must not leave stale frames behind
    result = extract_frames(
        ctx.input,
        ctx.out,
        _frames_config(ctx),
        on_progress=lambda done, total: ctx.progress(done, total, f"reading {ctx.input.name}"),
    )
    for warning in result.warnings:
        ctx.warn(warning)
    reasons: dict[str, int] = {}
    for frame in result.frames:
        if frame.get("reason"):
            reasons[frame["reason"]] = reasons.get(frame["reason"], 0) + 1
    return StageResult(
        ["images", "frames.json"], {"n_candidates": result.n_candidates, "n_kept": result.n_kept, "dropped": reasons}
    )


# ------------------------------------------------------------------------------------------- poses
def _poses_settings(ctx: RunContext) -> dict[str, Any]:
    """SfM's and the verification's configs, whether a suspect model is kept, and whether the sparse points bound
    the scene (``BOUNDED_PRESETS``)."""
    from nerftwin.capture.sfm import SfmConfig
    from nerftwin.capture.verify import BOUNDED_PRESETS as VERIFY_BOUNDED
    from nerftwin.capture.verify import VerifyConfig

    c = ctx.config
    sfm = SfmConfig(
        matcher=c.matcher,
        camera_model=c.camera_model,
        max_features=c.max_features,
        device=c.device,
        seed=c.seed,
        mapper=c.mapper,
    )
    return {
        "sfm": sfm,
        "verify": VerifyConfig(bounded=c.preset in VERIFY_BOUNDED, seed=c.seed),
        "accept_suspect": c.accept_suspect,
        "sparse_scene_box": c.preset in BOUNDED_PRESETS,
    }


def _poses(ctx: RunContext) -> StageResult:
    from nerftwin.capture.pose_folder import list_frames, pose_with_sfm
    from nerftwin.capture.sfm import check_config, resolve_mapper

    settings = _poses_settings(ctx)
    config = settings["sfm"]
    check_config(config)
    steps = {
        "extract": "extracting SIFT features",
        "match": "matching image pairs",
        "map": f"{resolve_mapper(config.mapper)} mapping",
    }
    verify = settings["verify"]
    n_images = len(list_frames(ctx.out)[0])
    running = {"step": ""}

    def on_step(step: str) -> None:
        running["step"] = steps.get(step, step)
        ctx.progress(None, None, running["step"])

    report = pose_with_sfm(
        ctx.out,
        config,
        on_step=on_step,
        on_registered=lambda n: ctx.progress(
            min(n, n_images), n_images, f"incremental mapping ({n} of {n_images} images registered)"
        ),
        verify=verify,
        accept_suspect=settings["accept_suspect"],
        on_progress=lambda done, total: ctx.progress(done, total, running["step"]),
    )
    for warning in report.warnings:
        ctx.warn(warning)
    outputs = ["transforms.json"] + [name for name in ("sparse", "sparse_pc.ply") if (ctx.out / name).exists()]
    verification = report.verification
    summary = {
        "n_images": report.n_images,
        "n_registered": report.n_registered,
        "unregistered": report.unregistered,
        "verdict": verification.verdict if verification else None,
        "failed_checks": [check.name for check in verification.failed_checks] if verification else [],
        "flagged": verification.flagged if verification else [],
    }
    start = report.sfm.focal_start if report.sfm is not None else None
    if start is not None:
        summary["focal_start"] = f"{start.focal_px:.1f} px ({start.source})" if start.focal_px else start.source
    if report.repair is not None and report.repair.repaired:
        summary["repaired_by"] = report.repair.kept.name
    if settings["sparse_scene_box"] and (ctx.out / "sparse_pc.ply").is_file():
        summary["scene_box"] = write_sparse_scene_box(ctx.transforms, ctx.out / "sparse_pc.ply").tolist()
    return StageResult(outputs, summary)


BOUNDED_PRESETS = ("tabletop", "object", "room")
"""Captures of a bounded scene: the field's box is the extent of COLMAP's sparse points, not of the cameras."""
SPARSE_BOX_PERCENTILE = 1.0
SPARSE_BOX_MARGIN = 0.1


def sparse_scene_box(
    xyz: np.ndarray, percentile: float = SPARSE_BOX_PERCENTILE, margin: float = SPARSE_BOX_MARGIN
) -> np.ndarray:
    """(2, 3) the sparse points' box (``scene.bounds.sparse_points_box``) with the run's percentile and margin."""
    from nerftwin.scene.bounds import sparse_points_box

    return sparse_points_box(xyz, percentile, margin)


def write_sparse_scene_box(transforms: Path, sparse_ply: Path) -> np.ndarray:
    """Set transforms.json's ``scene_box`` to the sparse points' box (``sparse_scene_box``); returns it.

    Without a box the trainer bounds the scene by the cameras and contracts the rest, which for a
    tabletop filmed from above leaves the parts themselves in the contracted, coarse region.
    """
    from nerftwin.io.atomic import write_json_atomic
    from nerftwin.io.ply import read_ply

    box = sparse_scene_box(read_ply(sparse_ply).xyz.astype(np.float64))
    meta = json.loads(transforms.read_text())
    meta["scene_box"] = {"min": box[0].tolist(), "max": box[1].tolist()}
    write_json_atomic(transforms, meta)
    return box


def _scale(ctx: RunContext) -> StageResult:
    from nerftwin.capture.scaling import scale_by_marker

    factor, info, warnings = scale_by_marker(
        ctx.transforms,
        float(ctx.config.marker_size),  # type: ignore[arg-type]
        on_view=lambda done, total: ctx.progress(done, total, "finding the ArUco marker"),
    )
    for warning in warnings:
        ctx.warn(warning)
    return StageResult(["transforms.json"], {"factor": factor, **info})


def _masks_config(ctx: RunContext):  # noqa: ANN202 - a MasksConfig
    from nerftwin.capture.hsv_masks import MasksConfig

    return MasksConfig()


def _masks(ctx: RunContext) -> StageResult:
    from nerftwin.capture.mask_folder import write_masks

    result = write_masks(
        ctx.data, _masks_config(ctx), on_progress=lambda done, total: ctx.progress(done, total, "masking the backdrop")
    )
    return StageResult(
        ["masks"],
        {
            "n_images": result.n_images,
            "kept_fraction": result.kept_fraction,
            "hsv_lower": list(result.lower),
            "hsv_upper": list(result.upper),
        },
    )


# ------------------------------------------------------------------------------------------- train
def _train_config(ctx: RunContext):  # noqa: ANN202
    from nerftwin.train.config import TrainConfig

    c = ctx.config
    return TrainConfig(
        model=c.model,
        max_steps=c.train_steps or None,  # 0: the model's default
        max_seconds=c.train_seconds,
        seed=c.seed,
        device=c.device,
        background=c.background,
        mask_mode="loss" if c.masks else "ignore",
        downscale=c.downscale,
        checkpoint_every=c.checkpoint_every,
    )


def _train(ctx: RunContext) -> StageResult:
    from nerftwin.io.runfile import CHECKPOINT_NAME
    from nerftwin.scene.dataset import dropped_missing_message, load_dataset
    from nerftwin.train.trainer import train

    run = ctx.out / RUN_FOLDER
    resume = "train" in ctx.resume and (run / CHECKPOINT_NAME).is_file()
    dataset = load_dataset(ctx.transforms, missing_images="drop" if ctx.config.drop_missing else "error")
    message = dropped_missing_message(dataset)
    if message:
        ctx.warn(message)
    result = train(
        dataset,
        run,
        _train_config(ctx),
        _model_overrides(ctx),
        resume=resume,
        overwrite=not resume,
        on_step=lambda step, total, m: ctx.progress(
            step, total, f"training  loss {m['loss']:.5f}  PSNR {m['psnr']:.2f} dB"
        ),
    )
    if result.stopped == "interrupted":
        raise KeyboardInterrupt
    return StageResult(
        [f"{RUN_FOLDER}/{CHECKPOINT_NAME}", f"{RUN_FOLDER}/config.json"],
        {
            "steps": result.step,
            "seconds": result.elapsed_s,
            "stopped": result.stopped,
            "train_psnr": result.psnr,
            "resumed": resume,
        },
    )


TRAIN_BUDGET = ("max_steps", "max_seconds")
"""Train options that set how long it trains: another budget continues the same run (``Stage.budget``)."""


def _model_overrides(ctx: RunContext) -> dict[str, Any]:
    """Model settings the run's options change: view-independent colour (``view_dependent`` off) for the fast model."""
    if ctx.config.model == "fast" and ctx.config.view_dependent is False:
        return {"sh_degree": 0}
    return {}


def _train_settings(ctx: RunContext) -> dict[str, Any]:
    """The training config less what a resumed training takes from the new call, and the model's settings."""
    from nerftwin.train.trainer import RESUME_OVERRIDES

    options = asdict(_train_config(ctx))
    for key in RESUME_OVERRIDES:
        options.pop(key, None)  # what a resumed training takes from the new call (the budget, the device, …)
    overrides = _model_overrides(ctx)
    return {**options, "model_overrides": overrides} if overrides else options


def _train_budget(ctx: RunContext) -> dict[str, Any]:
    config = _train_config(ctx)
    return {key: getattr(config, key) for key in TRAIN_BUDGET}


# -------------------------------------------------------------------------------------------- eval
def _checkpoint(ctx: RunContext):  # noqa: ANN202
    from nerftwin.device import torch_device
    from nerftwin.train.checkpoint import load_checkpoint

    return load_checkpoint(ctx.out / RUN_FOLDER, torch_device(ctx.config.device))


def _eval_config(ctx: RunContext):  # noqa: ANN202 - an EvalConfig (split test; train when the data has no test views)
    from nerftwin.evaluate.config import EvalConfig

    return EvalConfig(split="test", lpips_weights=ctx.config.lpips_weights)


def _eval(ctx: RunContext) -> StageResult:
    from nerftwin.evaluate.heldout import evaluate_run
    from nerftwin.scene.dataset import load_dataset

    ckpt = _checkpoint(ctx)
    dataset = load_dataset(ctx.transforms, missing_images="drop" if ctx.config.drop_missing else "error")
    config = _eval_config(ctx)
    split = config.split if len(dataset.split(config.split)) else "train"
    result = evaluate_run(
        ckpt,
        dataset,
        ctx.out / RUN_FOLDER,
        dataclasses.replace(config, split=split),
        on_image=lambda done, total: ctx.progress(done, total, f"evaluating {split} views"),
    )
    lpips = result["lpips"]["mean"] if result["lpips"] else None
    return StageResult(
        [f"{RUN_FOLDER}/eval.json"],
        {
            "split": split,
            "n_images": result["n_images"],
            "psnr": result["psnr"]["mean"],
            "ssim": result["ssim"]["mean"],
            "lpips": lpips,
        },
    )


# ------------------------------------------------------------------------------------------- cloud
def _cloud_config(ctx: RunContext):  # noqa: ANN202 - a CloudConfig
    from nerftwin.export.pointcloud import CloudConfig

    inset = CloudConfig.face_inset
    if ctx.results.get("poses", {}).get("scene_box") is not None:  # the box is the sparse points' widened by a margin:
        inset = SPARSE_BOX_MARGIN / 2.0 / (1.0 + 2.0 * SPARSE_BOX_MARGIN)  # leave out the outer half of that margin
    # the world-unit std filter and no spread filter: isolation's defaults were measured without them
    # (CloudConfig.std_per_footprint, .spread_ratio: the demo's box F 0.811 → 0.802 with spread_ratio 6)
    return CloudConfig(
        num_points=ctx.config.num_points,
        min_accumulation=ctx.config.min_accumulation,
        seed=ctx.config.seed,
        face_inset=inset,
        std_per_footprint=False,
        spread_ratio=0.0,
    )


def _cloud(ctx: RunContext) -> StageResult:
    from nerftwin.export.fromrun import export_cloud
    from nerftwin.io.ply import write_ply

    cloud, counts = export_cloud(
        _checkpoint(ctx),
        _cloud_config(ctx),
        on_view=lambda done, total: ctx.progress(done, total, "back-projecting views"),
    )
    if len(cloud) == 0:
        raise InputError("no point survived the export filters; train longer or lower --min-accumulation")
    write_ply(ctx.out / "cloud.ply", cloud)
    return StageResult(["cloud.ply"], {"n_points": len(cloud), **counts})


# ------------------------------------------------------------------------------------------ isolate
def scene_eps(ctx: RunContext, ckpt=None) -> float:  # noqa: ANN001
    """DBSCAN / recovery radius: the option, else 0.02 m when metric, else a fraction of the scene
    diagonal (the box of ``ckpt``, or the one ``run/config.json`` records beside the checkpoint: the isolate stage's
    key and its work both need it, and neither should load the whole field for six numbers)."""
    from nerftwin.io.runfile import CONFIG_NAME

    if ctx.config.eps is not None:
        return float(ctx.config.eps)
    meta = json.loads(ctx.transforms.read_text()) if ctx.transforms.suffix == ".json" else {}
    if meta.get("metric"):
        return METRIC_EPS
    if ckpt is not None:
        box = ckpt.frame.scene_box_world
    else:
        box = np.asarray(json.loads((ctx.out / RUN_FOLDER / CONFIG_NAME).read_text())["scene_box"], dtype=np.float64)
    diagonal = float(np.linalg.norm(np.diff(box, axis=0)))
    return RELATIVE_EPS * diagonal


def _isolate_config(ctx: RunContext):  # noqa: ANN202 - an IsolateConfig
    """The isolation settings; ε from ``scene_eps`` (the trained field's box when neither given nor metric)."""
    from nerftwin.isolate.pipeline import IsolateConfig

    eps = scene_eps(ctx)
    return IsolateConfig(
        eps=eps,
        recover_radius=eps,
        min_points=ctx.config.min_points,
        objects=str(ctx.config.objects),
        seed=ctx.config.seed,
        drop_on_planes=bool(ctx.config.drop_on_planes),
        eps_density=float(ctx.config.eps_density or 0.0),
    )


def _isolate(ctx: RunContext) -> StageResult:
    from nerftwin.io.ply import read_ply
    from nerftwin.isolate.outputs import write_isolation
    from nerftwin.isolate.pipeline import isolate_objects

    config = _isolate_config(ctx)
    config.validate()
    folder = ctx.out / OBJECTS_FOLDER
    if folder.is_dir():
        shutil.rmtree(folder)  # objects of an earlier run with other options would look like this run's
    points = read_ply(ctx.out / "cloud.ply")
    result = isolate_objects(points.xyz, points.rgb, config, on_step=lambda name: ctx.progress(None, None, name))
    summary = write_isolation(folder, points, result, config, source="cloud.ply")
    return StageResult(
        [f"{OBJECTS_FOLDER}/summary.json"],
        {"eps": config.eps, "n_objects": len(summary["objects"]), "objects": [o["file"] for o in summary["objects"]]},
    )


def _remove_settings(ctx: RunContext) -> dict[str, Any]:
    """The words (the heritage dictionaries, or the run's phrases), the removal config and the encoder."""
    from nerftwin.semantic.relevancy import dictionaries
    from nerftwin.semantic.removal import RemovalConfig

    c = ctx.config
    return {
        "words": dictionaries("heritage", keep=c.keep, remove=c.remove),
        "removal": RemovalConfig(mode="project"),
        "encoder": c.encoder,
        "encoder_weights": c.encoder_weights,
    }


def _remove(ctx: RunContext) -> StageResult:
    """001's removal by words, ConceptFusion-style (``--mode project``): no language head to train."""
    from nerftwin.device import torch_device
    from nerftwin.io.ply import read_ply
    from nerftwin.semantic.pipeline import remove_from_run, write_removal

    c = ctx.config
    settings = _remove_settings(ctx)
    cloud = read_ply(ctx.out / "cloud.ply")
    result = remove_from_run(
        ctx.out / RUN_FOLDER,
        cloud,
        settings["words"],
        settings["removal"],
        encoder_kind=settings["encoder"],
        encoder_weights=settings["encoder_weights"],
        data=ctx.data,
        device=torch_device(c.device).type,
        on_progress=lambda stage, done, total: ctx.progress(done, total, stage),
    )
    summary = write_removal(ctx.out / "cleaned.ply", cloud, result, source="cloud.ply")
    return StageResult(
        ["cleaned.ply", "removal.json"], {k: summary[k] for k in ("n_points", "n_kept", "n_removed", "n_unseen")}
    )


# ------------------------------------------------------------------------------------------- meshes
def _mesh_config(ctx: RunContext):  # noqa: ANN202
    from nerftwin.export.mesh import MeshConfig

    c = ctx.config
    return MeshConfig(
        resolution=c.mesh_resolution, texture=bool(c.texture), target_faces=c.target_faces, largest_component=True
    )


def _meshes_settings(ctx: RunContext) -> dict[str, Any]:
    """The objects' mesh config (the scene's is derived from it), the file format, and which objects step ran."""
    return {"mesh": _mesh_config(ctx), "format": ctx.config.mesh_format, "objects_step": ctx.config.objects_step}


def object_density(ckpt, xyz: np.ndarray, margin: float, radius: float):  # noqa: ANN001, ANN201
    """Density restricted to the neighbourhood of an object's points: zero farther than ``radius`` from them.

    Args:
        xyz: (N, 3) the object's points (world units).
    Returns:
        A density function (M, 3) → (M,) of world points, and the box (min (3,), max (3,)) to mesh over.
    """
    from scipy.spatial import cKDTree

    tree = cKDTree(xyz)
    box = ckpt.frame.scene_box_world
    lo = np.maximum(xyz.min(axis=0) - margin, box[0])
    hi = np.minimum(xyz.max(axis=0) + margin, box[1])

    def density(points: np.ndarray) -> np.ndarray:
        sigma = ckpt.density_world(points)
        near = tree.query(points, k=1, distance_upper_bound=radius)[0] <= radius
        return np.where(near, sigma, 0.0)

    return density, (lo, hi)


def _meshes(ctx: RunContext) -> StageResult:
    from nerftwin.export.fromrun import export_mesh, field_colour
    from nerftwin.export.grid import GridConfig, sample_grid
    from nerftwin.export.mesh import mesh_from_grid, write_mesh
    from nerftwin.io.ply import read_ply

    ckpt = _checkpoint(ctx)
    settings = _meshes_settings(ctx)
    config, suffix = settings["mesh"], settings["format"]
    ctx.progress(None, None, "meshing the whole scene")
    scene_config = dataclasses.replace(
        config, resolution=max(config.resolution, 256), texture=False, largest_component=False
    )
    mesh, level = export_mesh(
        ckpt, scene_config, on_chunk=lambda done, total: ctx.progress(done, total, "meshing the whole scene")
    )
    write_mesh(ctx.out / f"mesh.{suffix}", mesh)
    outputs = [f"mesh.{suffix}"]
    meshes = [{"file": f"mesh.{suffix}", "n_faces": int(len(mesh.faces)), "threshold": float(level)}]
    summary_path = ctx.out / OBJECTS_FOLDER / "summary.json"
    if settings["objects_step"] == "isolate" and summary_path.is_file():
        objects = json.loads(summary_path.read_text())["objects"]
        eps = scene_eps(ctx, ckpt)
        object_config = dataclasses.replace(config, threshold=level)  # the scene's iso-level: one surface for all
        for k, item in enumerate(objects):
            ctx.progress(k, len(objects), f"meshing {item['file']}")
            xyz = read_ply(ctx.out / OBJECTS_FOLDER / item["file"]).xyz.astype(np.float64)
            extent = float(np.max(xyz.max(axis=0) - xyz.min(axis=0)))
            density, (lo, hi) = object_density(
                ckpt, xyz, margin=0.5 * eps, radius=max(0.5 * eps, 3 * extent / config.resolution)
            )
            try:
                if not (lo < hi).all():
                    raise InputError("the object lies outside the scene box the field was trained in")
                grid = sample_grid(density, lo, hi, GridConfig(resolution=config.resolution))
                mesh, _ = mesh_from_grid(grid, object_config, colour_fn=field_colour(ckpt))
            except InputError as exc:
                ctx.warn(f"no mesh for {item['file']}: {exc}")
                continue
            rel = f"{OBJECTS_FOLDER}/{Path(item['file']).stem}.{suffix}"
            write_mesh(ctx.out / rel, mesh)
            outputs.append(rel)
            meshes.append({"file": rel, "n_faces": int(len(mesh.faces)), "threshold": float(level)})
    ctx.progress(len(meshes), len(meshes), "meshes written")
    return StageResult(outputs, {"n_meshes": len(meshes), "meshes": meshes})


# ------------------------------------------------------------------------------------------- report
def _report_config(ctx: RunContext):  # noqa: ANN202 - a ReportConfig
    from nerftwin.report.page import ReportConfig

    return ReportConfig()


def _report(ctx: RunContext) -> StageResult:
    from nerftwin.report.page import write_report

    ctx.progress(None, None, "writing report.html")
    path = write_report(ctx.out, config=_report_config(ctx))
    return StageResult([str(Path(path).relative_to(ctx.out))], {"report": str(path)})


def _has_images_to_pose(ctx: RunContext) -> bool:
    return ctx.kind in ("video", "photos")


def _scale_settings(ctx: RunContext) -> dict[str, Any]:
    return {"marker_size": ctx.config.marker_size}


def _posed_input(ctx: RunContext) -> list[Path]:
    if ctx.kind != "posed":
        return []
    return [ctx.transforms, ctx.data / "images"] if (ctx.data / "images").is_dir() else [ctx.transforms]


STAGE_LIST: tuple[Stage, ...] = (
    Stage("frames", (), _frames_config, _has_images_to_pose, _frames, external=lambda ctx: [ctx.input]),
    Stage("poses", ("frames",), _poses_settings, _has_images_to_pose, _poses),
    Stage(
        "scale",
        ("poses",),
        _scale_settings,
        lambda ctx: ctx.config.marker_size is not None,
        _scale,
        external=lambda ctx: [ctx.transforms] if ctx.kind == "posed" else [],
    ),
    Stage("masks", ("poses", "scale"), _masks_config, lambda ctx: ctx.config.masks, _masks),
    Stage(
        "train",
        ("poses", "scale", "masks"),
        _train_settings,
        lambda ctx: True,
        _train,
        external=_posed_input,
        budget=_train_budget,
    ),
    Stage("eval", ("train",), _eval_config, lambda ctx: True, _eval),
    Stage("cloud", ("train",), _cloud_config, lambda ctx: True, _cloud),
    Stage("isolate", ("cloud",), _isolate_config, lambda ctx: ctx.config.objects_step == "isolate", _isolate),
    Stage("remove", ("cloud",), _remove_settings, lambda ctx: ctx.config.objects_step == "remove", _remove),
    Stage("meshes", ("train", "isolate"), _meshes_settings, lambda ctx: True, _meshes),
    Stage(
        "report",
        ("frames", "poses", "train", "eval", "cloud", "isolate", "remove", "meshes"),
        _report_config,
        lambda ctx: ctx.config.report,
        _report,
    ),
)

STAGES: tuple[str, ...] = tuple(stage.name for stage in STAGE_LIST)
"""Every stage of a run, in order (a run uses those its input and preset need): ``--until`` and
``--from`` take these. A new stage is one more entry in ``STAGE_LIST`` and its function."""
