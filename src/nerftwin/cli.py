"""The ``nerftwin`` command line: the only place that parses arguments, prints for humans and exits."""

from __future__ import annotations

import json
import sys
import time
import traceback
from pathlib import Path
from typing import Optional

import numpy as np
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


# ------------------------------------------------------------------ plan: contact, capture (issue 11)
def parse_floats(text: str, count: int, what: str) -> list[float]:
    """Parse ``count`` comma-separated numbers (e.g. a bbox), raising InputError naming ``what``."""
    from nerftwin.errors import InputError

    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise InputError(f"{what} must be {count} comma-separated numbers, got {text!r}") from None
    if len(values) != count:
        raise InputError(f"{what} must be {count} comma-separated numbers, got {len(values)}")
    return values


def _load_density_grid(source: Path, bbox: Optional[str], resolution: int):  # noqa: ANN202
    """A density grid from a density.npz (cropped to --bbox) or from a run folder's field."""
    from nerftwin.errors import InputError
    from nerftwin.io.grid import DensityGrid, read_density_grid

    npz = source if source.suffix == ".npz" else source / "density.npz"
    if not npz.is_file():
        raise InputError(f"{source} is neither a density grid (.npz) nor a folder holding density.npz; run `nerftwin export grid` first")
    grid = read_density_grid(npz)
    if bbox is None:
        return grid
    values = parse_floats(bbox, 6, "--bbox")
    lo, hi = np.array(values[:3]), np.array(values[3:])
    if not (lo < hi).all():
        raise InputError(f"--bbox min {lo.tolist()} must be below max {hi.tolist()} on every axis")
    first = np.ceil((lo - grid.bbox_min) / grid.spacing - 1e-9).astype(int).clip(0, np.array(grid.density.shape) - 1)
    last = np.floor((hi - grid.bbox_min) / grid.spacing + 1e-9).astype(int).clip(0, np.array(grid.density.shape) - 1)
    if ((last - first) < 1).any():
        raise InputError(f"--bbox {values} does not overlap the grid's box {grid.bbox_min.tolist()}..{grid.bbox_max.tolist()} by two samples")
    crop = tuple(slice(a, b + 1) for a, b in zip(first, last))
    return DensityGrid(grid.density[crop], grid.points(first[None])[0], grid.points(last[None])[0], None if grid.rgb is None else grid.rgb[crop])


@plan_app.command("contact")
def plan_contact_command(
    source: Path = typer.Argument(..., help="A density grid (density.npz from `nerftwin export grid`) or a folder holding one."),
    output: Path = typer.Option(Path("waypoints.json"), "--output", "-o", help="waypoints.json to write (a PNG figure is written beside it)."),
    resolution: int = typer.Option(256, help="Grid samples along the longest box side when sampling a field."),
    bbox: Optional[str] = typer.Option(None, help="Crop box xmin,ymin,zmin,xmax,ymax,zmax in world units."),
    threshold: float = typer.Option(10.0, help="Density above which a grid point is occupied (003: 10)."),
    step: float = typer.Option(0.5, help="Distance from the centroid to each waypoint along the axis (world units)."),
    principal_axis: int = typer.Option(0, help="0 = line of best fit; 1, 2 = the minor axes."),
    max_variance: Optional[float] = typer.Option(None, help="Largest acceptable variance of the occupied points (world units²); default 0.25 × that of a uniform box."),
    force: bool = typer.Option(False, "--force", help="Write the plan even when the variance check fails."),
) -> None:
    """Contact waypoints from density: threshold → variance check → PCA line → two waypoints (003 §3.4)."""
    from nerftwin.io.atomic import write_json_atomic
    from nerftwin.plan.trajectory import ContactConfig, occupied_points, plan_contact
    from nerftwin.report.plots import plot_contact_plan

    grid = _load_density_grid(source, bbox, resolution)
    config = ContactConfig(threshold=threshold, step=step, principal_axis=principal_axis, max_variance=max_variance)
    plan = plan_contact(grid, config, force=force)
    write_json_atomic(output, plan)
    figure = plot_contact_plan(occupied_points(grid, threshold), plan, output.with_suffix(".png"))
    clearance = plan["clearance"]["max_density_before_target"]
    out.print(f"{plan['n_points']} occupied points, variance {plan['variance']:.4g}, direction {np.round(plan['direction'], 4).tolist()}")
    out.print(f"waypoints {np.round(plan['waypoints'], 4).tolist()}; highest density before the target {clearance:.3g}")
    out.print(f"wrote {output} and {figure}")


@plan_app.command("capture")
def plan_capture_command(
    bbox: str = typer.Option(..., help="Object box xmin,ymin,zmin,xmax,ymax,zmax in world units."),
    output: Path = typer.Option(Path("poses.json"), "--output", "-o", help="poses.json to write."),
    longitudes: int = typer.Option(12, help="Positions around the vertical axis (002: 12 × 30°)."),
    latitudes: int = typer.Option(9, help="Elevation rings (002: 9 × 20°)."),
    lat_range: str = typer.Option("-80,80", help="Lowest,highest elevation in degrees."),
    radius: Optional[float] = typer.Option(None, help="Camera distance from the box centre (default: from --fov and --fill)."),
    fov: float = typer.Option(60.0, help="Camera field of view in degrees, to choose the radius."),
    fill: float = typer.Option(0.8, help="Fraction of the view the box's bounding sphere should fill."),
    csv: Optional[Path] = typer.Option(None, help="Also write the poses as a CSV that `nerftwin poses --from-csv` reads."),
) -> None:
    """A structured capture plan: camera poses on longitude × latitude rings looking at the box (002 §3)."""
    from nerftwin.io.atomic import write_json_atomic, write_text_atomic
    from nerftwin.plan.capture import CaptureConfig, capture_csv, plan_capture

    values = parse_floats(bbox, 6, "--bbox")
    lat = parse_floats(lat_range, 2, "--lat-range")
    config = CaptureConfig(longitudes=longitudes, latitudes=latitudes, lat_range=(lat[0], lat[1]), radius=radius, fov_deg=fov, fill=fill)
    plan = plan_capture(np.array(values[:3]), np.array(values[3:]), config)
    write_json_atomic(output, plan)
    out.print(f"{len(plan['poses'])} poses at radius {plan['radius']:.4g} around {np.round(plan['center'], 4).tolist()}: wrote {output}")
    if csv is not None:
        write_text_atomic(csv, capture_csv(plan))
        out.print(f"wrote {csv}")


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
_NOT_BUILT_PLAN: list[tuple[str, str]] = []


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
