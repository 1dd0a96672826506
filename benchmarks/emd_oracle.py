"""What issue 9's EMD bar can reach at best: clouds from the *true* depth of the synthetic room; prints JSON.

No field, no encoder. Every training pixel of a room layout is back-projected from its true depth,
as ``export cloud`` back-projects rendered depth. Then three clouds are scored with 001's EMD
(``semantic.scoring.distance_scores``: unit sphere, trimmed to equal size):

- ``filled``: every pixel;
- ``oracle``: the pixels whose true label is furniture removed (a perfect removal);
- ``inpainted``: each removed pixel's ray continued to the architecture behind it (a perfect
  removal plus perfect filling of the holes = the emptied room seen from the same cameras).

against two empty rooms: the exact architectural surfaces (``surfaces``) and the emptied room seen
from the same cameras (``empty_render``, what 001's reconstruction of the emptied room stands for).

Layouts (``--layouts``, comma-separated):
- ``shipped``: ``synth room`` as it is (cameras on a 0.5 m circle looking outwards);
- ``occupied``: plus a bed, a wardrobe, a desk and a sofa (about 30 % of the pixels furniture);
- ``inward``: the shipped furniture, cameras on an ellipse near the walls looking across the room;
- ``inward_centre``: cameras as ``inward``, the table and three chairs in the middle of the room.

Usage: python benchmarks/emd_oracle.py [--size 64] [--views 48] [--layouts shipped,occupied,inward,inward_centre]
       [--record]
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from nerftwin.cameras import Cameras
from nerftwin.evaluate.compare import CompareConfig, compare_clouds
from nerftwin.scene.rays import camera_rays
from nerftwin.semantic.scoring import distance_scores
from nerftwin.synthetic import scenes
from nerftwin.synthetic.primitives import Box
from nerftwin.synthetic.scene import Scene, SceneObject
from table import add_record_option, recorded, row_id, signed, span

LAYOUTS = ("shipped", "occupied", "inward", "inward_centre")
ROWS = {"emd_oracle": {"size": 64, "views": 48, "layouts": tuple(sorted(LAYOUTS))}}
"""Row id → the configuration it measured."""
NUMBERS = ("no", "one", "two", "three", "four")


def goal_text(layouts: list[str]) -> str:
    """The table's goal: how many room layouts."""
    count = NUMBERS[len(layouts)] if len(layouts) < len(NUMBERS) else str(len(layouts))
    return f"how far 001's EMD can drop at best (true depth, {count} room layout{'s' if len(layouts) != 1 else ''})"


def figure_text(result: dict) -> str:
    """The table's figure: the EMD's change over the layouts (range, per cent), against each empty room."""

    def change(reference: str, drop: str) -> str:
        values = [-entry[reference][drop] for entry in result["layouts"].values()]
        return span(values, lambda v: signed(100 * v, 0)) + " %"

    return (
        f"exact surfaces: exact removal {change('surfaces', 'drop_oracle')}, + perfect filling "
        f"{change('surfaces', 'drop_inpainted')}; emptied room from the same cameras: exact removal "
        f"{change('empty_render', 'drop_oracle')}"
    )


def chair(name: str, x: float, y: float, back: tuple[float, float]) -> SceneObject:
    """A chair centred on (x, y) with its back offset ``back`` (dx, dy) from the seat's centre."""
    legs = [Box((x + sx * 0.18, y + sy * 0.18, 0.21), (0.02, 0.02, 0.21)) for sx in (-1, 1) for sy in (-1, 1)]
    half = (0.02, 0.22) if back[0] else (0.22, 0.02)
    return SceneObject(
        name,
        "chair",
        (0.20, 0.30, 0.72),
        [Box((x, y, 0.445), (0.22, 0.22, 0.025)), Box((x + back[0], y + back[1], 0.77), (*half, 0.3)), *legs],
    )


def room(layout: str, furnished: bool) -> Scene:
    """The synthetic room (textured) with ``layout``'s furniture; only the architecture when not ``furnished``."""
    scene = scenes.room_scene(texture=True, furnished=furnished)
    if not furnished:
        return scene
    if layout == "occupied":
        scene.objects.extend(
            [
                SceneObject("bed", "bed", (0.85, 0.85, 0.80), [Box((-1.0, 0.7, 0.25), (0.95, 0.45, 0.25))]),
                SceneObject("wardrobe", "cabinet", (0.40, 0.25, 0.12), [Box((1.65, 0.9, 1.0), (0.3, 0.55, 1.0))]),
                SceneObject(
                    "desk",
                    "desk",
                    (0.30, 0.45, 0.30),
                    [
                        Box((0.3, 1.2, 0.75), (0.6, 0.25, 0.03)),
                        Box((-0.25, 1.2, 0.36), (0.03, 0.25, 0.36)),
                        Box((0.85, 1.2, 0.36), (0.03, 0.25, 0.36)),
                    ],
                ),
                SceneObject(
                    "sofa",
                    "sofa",
                    (0.55, 0.15, 0.20),
                    [Box((-0.6, -1.1, 0.22), (0.8, 0.35, 0.22)), Box((-0.6, -1.35, 0.5), (0.8, 0.1, 0.3))],
                ),
            ]
        )
    elif layout == "inward_centre":
        scene.objects = [o for o in scene.objects if o.architectural or o.name in ("lamp", "shelf")]
        legs = [Box((sx * 0.55, sy * 0.35, 0.36), (0.025, 0.025, 0.36)) for sx in (-1, 1) for sy in (-1, 1)]
        scene.objects.append(
            SceneObject("table", "table", (0.62, 0.22, 0.14), [Box((0.0, 0.0, 0.74), (0.6, 0.4, 0.02)), *legs])
        )
        scene.objects.extend(
            [
                chair("chair_a", -0.3, -0.65, (0.0, -0.2)),
                chair("chair_b", 0.35, 0.65, (0.0, 0.2)),
                chair("chair_c", 0.9, -0.1, (0.2, 0.0)),
            ]
        )
    return scene


def cameras(layout: str, views: int, size: int) -> Cameras:
    """The shipped walk-through, or (``inward*``) the same path turned round: each camera moved out
    from the 0.5 m circle to an ellipse 1.54 × 1.1 m and turned 180° about the vertical, so it looks
    across the room with the same pitch and sway."""
    shipped = scenes.camera_path("room", views, size)
    if not layout.startswith("inward"):
        return shipped
    centre = np.asarray(scenes.CAMERA_PATHS["room"].center)
    c2w = shipped.c2w.copy()
    c2w[:, :3, :3] = np.diag([-1.0, -1.0, 1.0]) @ c2w[:, :3, :3]  # 180° about world z
    c2w[:, :2, 3] = (
        centre[:2] + (c2w[:, :2, 3] - centre[:2]) * np.array([1.54, 1.1]) / scenes.CAMERA_PATHS["room"].radius
    )
    return Cameras(c2w, shipped.fx, shipped.fy, shipped.cx, shipped.cy, shipped.width, shipped.height)


def true_depth_cloud(scene: Scene, cams: Cameras) -> tuple[np.ndarray, np.ndarray]:
    """Every pixel of every view back-projected from its true depth: points (N, 3) and labels (N,)."""
    points, labels = [], []
    for i in range(len(cams)):
        out = scene.render(cams, i, supersample=1)
        depth, label = out["depth"].reshape(-1), out["label"].reshape(-1)
        origins, directions = camera_rays(cams, i, normalize=False)  # ray parameter = depth along the optical axis
        hit = np.isfinite(depth)
        points.append(origins[hit] + directions[hit] * depth[hit][:, None])
        labels.append(label[hit])
    return np.concatenate(points), np.concatenate(labels)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--size", type=int, default=64)
    parser.add_argument("--views", type=int, default=48)
    parser.add_argument("--layouts", default=",".join(LAYOUTS))
    add_record_option(parser)
    args = parser.parse_args()
    config = CompareConfig(normalize="unit", trim_to_equal=True, fscore_tau=0.01)
    results = {}
    for layout in args.layouts.split(","):
        if layout not in LAYOUTS:
            raise SystemExit(f"--layouts: choose from {', '.join(LAYOUTS)}, got {layout!r}")
        cams = cameras(layout, args.views, args.size)
        full, empty = room(layout, True), room(layout, False)
        xyz, label = true_depth_cloud(full, cams)
        furniture = np.isin(label, [k + 1 for k, o in enumerate(full.objects) if not o.architectural])
        inpainted, _ = true_depth_cloud(empty, cams)
        arch = [k for k, o in enumerate(empty.objects) if o.architectural]
        surfaces = empty.sample_surfaces(5000.0, np.random.default_rng(0), objects=arch)["xyz"]
        entry: dict = {"points": len(xyz), "furniture_share": round(float(furniture.mean()), 4)}
        for name, reference in (("surfaces", surfaces), ("empty_render", inpainted)):
            scores = distance_scores(xyz, furniture, furniture, reference)
            filled = scores["emd_filled"]
            entry[name] = {
                "emd_filled": round(filled, 4),
                "emd_oracle": round(scores["emd_oracle"], 4),
                "drop_oracle": round(1.0 - scores["emd_oracle"] / filled, 3),
            }
            if name == "surfaces":  # against empty_render the inpainted cloud is the reference itself
                filled_in = compare_clouds(inpainted, reference, config).summary["emd"]
                entry[name].update(
                    {"emd_inpainted": round(filled_in, 4), "drop_inpainted": round(1.0 - filled_in / filled, 3)}
                )
        results[layout] = entry
        print(json.dumps({layout: entry}), flush=True)
    report = {"benchmark": "emd_oracle", "size": args.size, "views": args.views, "layouts": results}
    print(json.dumps(report))
    layouts = args.layouts.split(",")
    row = row_id("emd_oracle", {"size": args.size, "views": args.views, "layouts": tuple(sorted(layouts))}, ROWS)
    recorded(args, row, "`emd_oracle.py`", goal_text(layouts), figure_text(report))


if __name__ == "__main__":
    main()
