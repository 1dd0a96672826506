"""``nerftwin remove`` as library calls: the input cloud, the embeddings (field or projection), the outputs.

Outputs beside ``cleaned.ply`` (all in the world frame of transforms.json):

- ``cleaned.ply``: the kept points with every input property;
- ``removal.json``: counts per phrase, the rule and margin, the scales, inputs and outputs;
- ``<stem>_relevancy.ply``: the kept points (all points with ``save_removed``) coloured blue (sure
  keep) to red (removed) by best remove − best keep relevancy, with ``relevancy_keep``,
  ``relevancy_remove`` and ``removed`` properties;
- ``<stem>_removed.ply``: the removed points, only when asked (they may show private things).
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any, Callable

import numpy as np

from nerftwin.errors import InputError
from nerftwin.io.ply import PointCloud, read_ply, write_ply
from nerftwin.io.runfile import checkpoint_path
from nerftwin.semantic.encoders import DEFAULT_ARCH, ImageTextEncoder, build_encoder
from nerftwin.semantic.relevancy import Dictionaries
from nerftwin.semantic.removal import (
    RemovalConfig,
    RemovalResult,
    candidate_scales,
    field_embedder,
    preview_colours,
    projection_embedder,
    remove_by_words,
    sightings,
)
from nerftwin.train.checkpoint import Checkpoint, load_checkpoint

Stage = Callable[[str, int, int], None]
"""(stage name, done, total) progress."""


def run_folder(run: str | os.PathLike[str]) -> Path:
    """The run folder of a run folder or its checkpoint file."""
    return checkpoint_path(run).parent


def input_cloud(
    ckpt: Checkpoint,
    run: str | os.PathLike[str],
    cloud: str | os.PathLike[str] | None = None,
    on_progress: Stage | None = None,
) -> tuple[PointCloud, str]:
    """The cloud to clean: ``cloud``, else ``RUN/../cloud.ply`` when present, else exported now (export cloud defaults).

    Returns:
        the cloud and where it came from.
    """
    if cloud is not None:
        path = Path(cloud)
        if not path.is_file():
            raise InputError(f"--cloud {path} does not exist; export one with `nerftwin export cloud RUN -o cloud.ply`")
        return read_ply(path), str(path)
    beside = run_folder(run).parent / "cloud.ply"
    if beside.is_file():
        return read_ply(beside), str(beside)
    from nerftwin.export.fromrun import export_cloud

    exported, _ = export_cloud(
        ckpt, on_view=None if on_progress is None else (lambda d, t: on_progress("exporting the cloud", d, t))
    )
    return exported, f"exported from {run_folder(run)} (export cloud defaults)"


def remove_from_run(
    run: str | os.PathLike[str],
    cloud: PointCloud,
    words: Dictionaries,
    config: RemovalConfig = RemovalConfig(),
    encoder_kind: str | None = None,
    encoder_weights: str | os.PathLike[str] | None = None,
    encoder_arch: str = DEFAULT_ARCH,
    data: str | os.PathLike[str] | None = None,
    device: str = "cpu",
    ckpt: Checkpoint | None = None,
    encoder: ImageTextEncoder | None = None,
    on_progress: Stage | None = None,
    on_status: Callable[[str], None] | None = None,
) -> RemovalResult:
    """Classify every point of ``cloud`` (world frame) with the run's language head or by projection.

    Args:
        encoder_kind: "openclip" or "test"; None: the one the language head was trained with
            (field) or "openclip" (project).
        data: the data set (project mode; default: the folder the run was trained on).

    Raises:
        CheckpointError: ``mode="field"`` on a run trained without ``--language``.
        InputError: an encoder other than the head's; missing weights; a data set that does not match.
    """
    from nerftwin.semantic.training import load_language

    progress = on_progress or (lambda stage, done, total: None)
    ckpt = ckpt or load_checkpoint(run, device=device)
    xyz = np.asarray(cloud.xyz, dtype=np.float64)
    if len(xyz) == 0:
        raise InputError("the cloud to clean has no points")
    extra: dict[str, Any] = {}
    if config.mode == "field":
        head = load_language(run, device=device)
        kind = encoder_kind or head.encoder_kind
        encoder = encoder or build_encoder(kind, encoder_weights, encoder_arch, device)
        if encoder.identity() != head.encoder:
            raise InputError(
                f"the language head of {run_folder(run)} was trained with encoder {head.encoder}, "
                f"not {encoder.identity()}; "
                f"pass the same --encoder (and --encoder-weights) it was trained with"
            )
        embed = field_embedder(head, ckpt.frame, xyz)
        candidates = candidate_scales(float(head.scale_range[0]), float(head.scale_range[1]), config.auto_scales)
        n_unseen = 0
    else:
        from nerftwin.export.fromrun import rendered_distances
        from nerftwin.scene.dataset import load_dataset
        from nerftwin.semantic.pyramid import PyramidConfig, dataset_pyramid

        kind = encoder_kind or "openclip"
        encoder = encoder or build_encoder(kind, encoder_weights, encoder_arch, device)
        if data is None and not Path(ckpt.data_root).exists():
            raise InputError(
                f"--mode project needs the run's images: its data set {ckpt.data_root} is not found from here; "
                "pass --data DATA"
            )
        dataset = load_dataset(data if data is not None else ckpt.data_root)
        if len(dataset) != len(ckpt.cameras):
            raise InputError(
                f"the data set has {len(dataset)} images but the run was trained on {len(ckpt.cameras)}; "
                "pass --data with the run's data set"
            )
        downscale = int(ckpt.train_config.get("downscale", 1))
        train_index = np.asarray(ckpt.splits.get("train", np.arange(len(ckpt.cameras))))
        pyramid = dataset_pyramid(
            dataset,
            train_index,
            encoder,
            PyramidConfig(downscale=downscale),
            on_image=lambda d, t: progress("crop pyramid", d, t),
            on_status=on_status,
        )
        cameras = ckpt.cameras.scaled(1.0 / downscale) if downscale != 1 else ckpt.cameras
        seen = sightings(
            xyz,
            cameras,
            train_index,
            rendered_distances(ckpt, cameras),
            config.depth_tolerance,
            on_view=lambda d, t: progress("finding the points in the views", d, t),
        )
        embed = projection_embedder(seen, pyramid, len(xyz))
        fr = pyramid.config.fractions
        if len(seen.point) == 0:
            raise InputError(
                "no point of the cloud is visible in any training view; is it the cloud of this run (world frame)?"
            )
        candidates = candidate_scales(
            float(np.percentile(seen.size_per_fraction, 5) * fr[0]),
            float(np.percentile(seen.size_per_fraction, 95) * fr[-1]),
            config.auto_scales,
        )
        n_unseen = int(len(xyz) - len(np.unique(seen.point)))
        extra["sightings"] = int(len(seen.point))
    result = remove_by_words(
        len(xyz),
        embed,
        encoder,
        words,
        candidates,
        config,
        on_progress=lambda d, t: progress("scoring the points", d, t),
    )
    result.unseen = n_unseen
    result.extra.update(extra, encoder=encoder.identity(), encoder_kind=kind, config=dataclasses.asdict(config))
    return result


def output_paths(output: str | os.PathLike[str]) -> dict[str, Path]:
    """cleaned, removal (json), preview and removed paths for ``-o cleaned.ply``."""
    output = Path(output)
    if output.suffix.lower() != ".ply":
        raise InputError(f"-o must name a .ply file, got {output}")
    return {
        "cleaned": output,
        "removal": output.parent / "removal.json",
        "preview": output.with_name(output.stem + "_relevancy.ply"),
        "removed": output.with_name(output.stem + "_removed.ply"),
    }


def write_removal(
    output: str | os.PathLike[str], cloud: PointCloud, result: RemovalResult, source: str, save_removed: bool = False
) -> dict[str, Any]:
    """Write cleaned cloud, preview, optional removed cloud and (last) ``removal.json``; returns the summary."""
    from nerftwin.io.atomic import write_json_atomic

    paths = output_paths(output)
    paths["cleaned"].parent.mkdir(parents=True, exist_ok=True)
    removed = result.removed
    write_ply(paths["cleaned"], cloud.subset(~removed))
    c = result.classification
    shown = np.ones(len(removed), dtype=bool) if save_removed else ~removed  # privacy: removed points only when asked
    preview = PointCloud(
        cloud.xyz,
        preview_colours(c.best_keep, c.best_remove),
        extra={
            "relevancy_keep": c.best_keep.astype(np.float32),
            "relevancy_remove": c.best_remove.astype(np.float32),
            "removed": removed.astype(np.uint8),
        },
    )
    write_ply(paths["preview"], preview.subset(shown))
    written = {"cleaned": str(paths["cleaned"]), "preview": str(paths["preview"])}
    if save_removed:
        write_ply(paths["removed"], cloud.subset(removed))
        written["removed"] = str(paths["removed"])
    elif paths["removed"].exists():
        paths["removed"].unlink()  # a stale file from an earlier run would contradict removal.json
    summary = {**result.summary(), "input": source, "outputs": written}
    write_json_atomic(paths["removal"], summary)
    return summary
