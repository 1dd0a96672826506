"""Rescale a posed data set to metres from an ArUco marker seen in its images (``nerftwin scale``)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Callable

from nerftwin.capture.marker import DEFAULT_DICTIONARY, marker_scale
from nerftwin.capture.pose_folder import rescale_dataset

EDGE_SPREAD_WARNING = 0.05
"""Relative spread of the triangulated marker's edges above which the scale is flagged as doubtful."""


def scale_by_marker(
    transforms: str | os.PathLike[str],
    marker_size: float,
    dictionary: str = DEFAULT_DICTIONARY,
    marker_id: int | None = None,
    on_view: Callable[[int, int], None] | None = None,
) -> tuple[float, dict[str, Any], list[str]]:
    """Find the marker in every image of ``transforms`` and rescale the data set in place to metres.

    Returns:
        (factor applied, the info block written into transforms.json, warnings).

    Raises:
        PoseError: the marker is seen in fewer than two frames or its views are degenerate.
    """
    from nerftwin.scene.dataset import load_dataset

    path = Path(transforms)
    dataset = load_dataset(path)

    def images():  # noqa: ANN202
        for k in range(len(dataset)):
            yield dataset.image(k)
            if on_view is not None:
                on_view(k + 1, len(dataset))

    result = marker_scale(dataset.cameras, images(), float(marker_size), dictionary=dictionary, marker_id=marker_id)
    info = {
        "method": "marker",
        "marker_size": float(marker_size),
        "dictionary": dictionary,
        "marker_id": result.marker_id,
        "n_views": len(result.views),
        "edge_spread": result.edge_spread,
        "reprojection_error_px": result.reprojection_error_px,
    }
    warnings = []
    if result.edge_spread > EDGE_SPREAD_WARNING:
        warnings.append(
            f"the triangulated marker's edges differ by {100 * result.edge_spread:.0f} %; "
            "the scale may be off (poses or detections are poor)"
        )
    rescale_dataset(path, result.factor, info)
    return result.factor, info, warnings
