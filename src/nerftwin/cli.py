"""The ``nerftwin`` command line: the only place that parses arguments, prints for humans and exits."""

from __future__ import annotations

import json
import sys
import time
import traceback
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table

from nerftwin import __version__
from nerftwin.errors import NerftwinError, NotAvailableError

app = typer.Typer(
    name="nerftwin",
    help="Handheld video → clean, measured digital twin with neural radiance fields.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode="rich",
)
export_app = typer.Typer(help="Geometry out of a trained field: point cloud, density grid, mesh.", no_args_is_help=True)
plan_app = typer.Typer(help="Robot plans from a field: contact waypoints, structured capture poses.", no_args_is_help=True)
app.add_typer(export_app, name="export")
app.add_typer(plan_app, name="plan")

console = Console(stderr=True)
out = Console()
_state = {"verbose": False}


def _version(value: bool) -> None:
    if value:
        out.print(f"nerftwin {__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Show full tracebacks on errors."),
    version: Optional[bool] = typer.Option(None, "--version", callback=_version, is_eager=True, help="Print the version and exit."),
) -> None:
    _state["verbose"] = verbose


def _progress() -> Progress:
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=console,
        transient=False,
    )


# --------------------------------------------------------------------------------------- synth
@app.command()
def synth(
    scene: str = typer.Argument(..., help="Scene: tabletop, room, room_empty or object."),
    output: Path = typer.Option(..., "--output", "-o", help="Folder to write the data set into."),
    size: int = typer.Option(128, help="Image width and height in pixels."),
    views: int = typer.Option(60, help="Number of camera views along the path."),
    video: bool = typer.Option(False, "--video/--no-video", help="Also write the views as video.mp4 (H.264)."),
    texture: bool = typer.Option(False, "--texture/--no-texture", help="Add a solid noise texture so structure from motion can match features."),
    seed: int = typer.Option(0, help="Seed of the ground-truth surface sampling."),
    supersample: int = typer.Option(2, help="s×s samples per pixel (anti-aliasing)."),
) -> None:
    """Render a synthetic scene with exact ground truth (posed images, masks, labels, depth, surface points)."""
    from nerftwin.synthetic import write_synthetic

    start = time.perf_counter()
    with _progress() as progress:
        task = progress.add_task(f"rendering {scene}", total=views)
        result = write_synthetic(scene, output, size=size, views=views, video=video, texture=texture, seed=seed, supersample=supersample,
                                 on_view=lambda done, total: progress.update(task, completed=done))
    out.print(f"wrote {result.n_views} views ({size}×{size}) and {result.n_gt_points} ground-truth points to {result.root} in {time.perf_counter() - start:.1f} s")
    if result.video is not None:
        out.print(f"video: {result.video}")


# ---------------------------------------------------------------------------------------- info
@app.command()
def info(
    data: Path = typer.Argument(..., help="A data folder or transforms file (nerfstudio, instant-ngp, Blender, LLFF)."),
    as_json: bool = typer.Option(False, "--json", help="Print JSON instead of a table."),
    drop_missing: bool = typer.Option(False, "--drop-missing", help="Leave out frames whose image file is missing instead of failing."),
) -> None:
    """Describe a posed data set: format, images, resolution, splits, scene box."""
    from nerftwin.scene.dataset import load_dataset

    dataset = load_dataset(data, missing_images="drop" if drop_missing else "error")
    summary = dataset.summary()
    dropped = dataset.metadata.get("dropped_missing", [])
    if dropped:
        console.print(f"[yellow]warning:[/yellow] left out {len(dropped)} frames whose image is missing")
    summary["n_dropped_missing"] = len(dropped)
    if as_json:
        out.print_json(json.dumps(summary))
        return
    table = Table(title=f"data set {data}", show_header=False)
    for key, value in summary.items():
        table.add_row(key, str(value))
    out.print(table)


# ---------------------------------------------------------------------------------------- demo
@app.command()
def demo(
    output: Path = typer.Option(Path("demo_out"), "--output", "-o", help="Folder for the demo's outputs."),
    size: int = typer.Option(96, help="Image size of the synthetic capture."),
    views: int = typer.Option(40, help="Number of views of the synthetic capture."),
) -> None:
    """Run the pipeline stages built so far on a synthetic green-screen tabletop capture."""
    from nerftwin.io.ply import read_ply
    from nerftwin.io.video import count_video_frames
    from nerftwin.scene.dataset import load_dataset
    from nerftwin.synthetic import write_synthetic

    data = output / "capture"
    with _progress() as progress:
        task = progress.add_task("rendering the tabletop capture", total=views)
        result = write_synthetic("tabletop", data, size=size, views=views, video=True, texture=True,
                                 on_view=lambda done, total: progress.update(task, completed=done))
    nerfstudio = load_dataset(data / "transforms.json")
    blender = load_dataset(data / "transforms_train.json")
    assert result.video is not None
    n_video = count_video_frames(result.video)
    gt = read_ply(data / "gt" / "points.ply")
    table = Table(title="nerftwin demo (stages built so far)")
    table.add_column("step")
    table.add_column("result")
    table.add_row("synthetic capture", f"{result.n_views} views {size}×{size}, video {result.video}")
    table.add_row("video decoded (PyAV)", f"{n_video} frames")
    table.add_row("nerfstudio transforms.json", f"{len(nerfstudio)} images, splits {nerfstudio.summary()['splits']}")
    table.add_row("Blender transforms_*.json", f"{len(blender)} images, splits {blender.summary()['splits']}")
    table.add_row("ground truth", f"{len(gt)} surface points, {len(set(gt.extra['label'].tolist()))} labels")
    out.print(table)
    missing = ", ".join(name for name, _ in _NOT_BUILT)
    out.print(f"[dim]not built yet: {missing}[/dim]")
    out.print(f"outputs written to {output.resolve()}")


# ------------------------------------------------------------ capture: frames, masks (issue 3)


# ------------------------------------------------------------------ poses: poses, scale (issue 4)


# --------------------------------------------------------- engine: train, eval, render (issue 5)


# ------------------------------------------------------------------------- isolate (issue 8)


# ------------------------------------------------------------------------- compare (issue 10)


# ------------------------------------------------------------------- stages not yet available
_NOT_BUILT = [
    ("frames", "video → frames with quality filtering (issue: Capture)"),
    ("masks", "HSV image masks (issue: Capture)"),
    ("poses", "COLMAP / known poses → transforms.json (issue: Poses)"),
    ("scale", "metric scale from a marker or a known distance (issue: Poses)"),
    ("train", "train a radiance field (issue: Radiance-field engine)"),
    ("eval", "PSNR / SSIM / LPIPS on held-out views (issue: Radiance-field engine)"),
    ("render", "novel views along an orbit (issue: Radiance-field engine)"),
    ("isolate", "HSV → DBSCAN → recovery: one cloud per object (issue: Isolate objects)"),
    ("remove", "language-query removal of furniture and clutter (issue: Remove by words)"),
    ("compare", "Chamfer / EMD / F-score between clouds and meshes (issue: Compare)"),
    ("run", "video → twin in one command (issue: One command)"),
    ("report", "HTML report of a run (issue: One command)"),
    ("view", "browser viewer (issue: One command)"),
]
_NOT_BUILT_EXPORT = [
    ("cloud", "dense coloured point cloud from a trained field (issue: Export)"),
    ("grid", "density grid over a box (issue: Export)"),
    ("mesh", "marching-cubes mesh, textured, simplified (issue: Export)"),
]
_NOT_BUILT_PLAN = [
    ("contact", "density → contact waypoints (issue: Plan)"),
    ("capture", "structured capture poses around a box (issue: Plan)"),
]


def _not_built(group: typer.Typer, name: str, what: str, prefix: str = "") -> None:
    full = f"{prefix}{name}"

    def command(ctx: typer.Context) -> None:
        raise NotAvailableError(f"`nerftwin {full}` is not available yet ({what}); nothing was done")

    command.__doc__ = f"(not available yet) {what}."
    group.command(name=name, context_settings={"allow_extra_args": True, "ignore_unknown_options": True, "help_option_names": []})(command)


for _name, _what in _NOT_BUILT:
    _not_built(app, _name, _what)
for _name, _what in _NOT_BUILT_EXPORT:
    _not_built(export_app, _name, _what, "export ")
for _name, _what in _NOT_BUILT_PLAN:
    _not_built(plan_app, _name, _what, "plan ")


def main() -> None:
    """Console entry point: run the app, turning nerftwin errors into one line and an exit code.

    Exit codes: 0 success, 1 error, 2 usage error or a stage that is not available yet, 130 interrupted.
    """
    try:
        app()
    except NotAvailableError as exc:
        console.print(f"[yellow]not available:[/yellow] {exc}")
        sys.exit(2)
    except NerftwinError as exc:
        if _state["verbose"]:
            traceback.print_exc()
        console.print(f"[red]error:[/red] {exc}", highlight=False)
        sys.exit(1)
    except KeyboardInterrupt:
        console.print("[red]interrupted[/red]")
        sys.exit(130)


if __name__ == "__main__":
    main()
