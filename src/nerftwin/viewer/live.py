"""A live view of a training run (``nerftwin train --view``): a viser server that shows the training
cameras as frustums and the current render from a chosen one, with the step, loss and PSNR.

Rendering happens only in the training thread, between steps, through the trainer's ``on_state``
hook: viser's threads merely record which camera was chosen, so they never touch the model while an
optimisation step runs.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import torch

from nerftwin.cameras import Cameras
from nerftwin.errors import InputError
from nerftwin.io.images import to_uint8
from nerftwin.render.renderer import render_camera
from nerftwin.scene.dataset import Dataset
from nerftwin.train.checkpoint import Checkpoint
from nerftwin.viewer.config import LiveViewConfig
from nerftwin.viewer.scene import FRUSTUM_COLOUR, SceneLayers, add_camera_frustums
from nerftwin.viewer.server import Viewer, import_viser

CHOSEN_COLOUR = (230, 120, 20)
TEXT_INTERVAL_S = 0.5
"""Between renders, the step / loss / PSNR text is refreshed at most this often."""


def preview_camera(cameras: Cameras, index: int, max_side: int) -> Cameras:
    """Camera ``index`` of ``cameras`` alone, scaled so its longest side is at most ``max_side`` pixels."""
    view = cameras[int(index)]
    side = int(max(view.width[0], view.height[0]))
    return view.scaled(max_side / side) if side > max_side else view


def render_preview(state: Checkpoint, index: int, max_side: int, chunk: int = 8192) -> np.ndarray:
    """The model's current view from world-frame camera ``index`` of ``state.cameras``, at reduced size.

    Returns:
        (h, w, 3) uint8 RGB, h and w at most ``max_side``.
    """
    with torch.no_grad():
        out = render_camera(
            state.model,
            state.frame,
            preview_camera(state.cameras, index, max_side),
            0,
            state.render_background(),
            chunk,
        )
    return to_uint8(out["rgb"])


def _resize(image: np.ndarray, width: int, height: int) -> np.ndarray:
    """(H, W, 3) float in [0, 1] → (height, width, 3) uint8 (area-averaged)."""
    from PIL import Image

    pil = Image.fromarray(to_uint8(image))
    return np.asarray(pil.resize((width, height), Image.BOX) if pil.size != (width, height) else pil)


class LiveView:
    """A running live view of training; create it with :func:`start_live_view`.

    Attributes:
        viewer: the viser server and its scene (camera frustums), with ``url`` and ``stop``.
        train_index: (T,) data-set indices of the training cameras, in dropdown order.
        labels: (T) dropdown labels of those cameras.
        camera: the dropdown handle that chooses the camera.
        image: the GUI image handle holding the latest render, (h, w, 3) uint8.
        truth: the GUI image handle holding the chosen training image at the same size.
        text: the markdown handle with step, loss and PSNR.
        frustums: (T) frustum handles; the chosen one is drawn in orange and holds the render too.
        rendered: (step, data-set camera index) of every render so far.
    """

    def __init__(self, viewer: Viewer, dataset: Dataset, train_index: np.ndarray, config: LiveViewConfig) -> None:
        server = viewer.server
        self.viewer = viewer
        self.config = config
        self._dataset = dataset
        self.train_index = train_index
        names = [dataset.image_paths[i].name for i in train_index]
        self.labels = [f"{k}: {name}" for k, name in enumerate(names)]
        self._by_label = {label: k for k, label in enumerate(self.labels)}
        self._requested = min(config.camera, len(train_index) - 1)
        self._shown: int | None = None
        self._text_time = 0.0
        self.rendered: list[tuple[int, int]] = []
        self.frustums = [server.scene.get_handle_by_name(name) for name in viewer.layers.layers["cameras"]]
        blank = preview_camera(dataset.cameras, int(train_index[self._requested]), config.max_side)
        placeholder = np.full((int(blank.height[0]), int(blank.width[0]), 3), 128, dtype=np.uint8)
        with server.gui.add_folder("Live training view"):
            self.text = server.gui.add_markdown("waiting for the first step")
            self.camera = server.gui.add_dropdown("camera", self.labels, initial_value=self.labels[self._requested])
            self.image = server.gui.add_image(placeholder, label="render")
            self.truth = server.gui.add_image(placeholder, label="training image")
        self.viewer.controls["camera"] = self.camera

        @self.camera.on_update
        def _(_event: Any) -> None:  # viser's thread: only note the choice; the training thread renders
            self._requested = self._by_label[self.camera.value]

        for k, handle in enumerate(self.frustums):
            handle.on_click(lambda _event, k=k: setattr(self.camera, "value", self.labels[k]))
        self._mark(self._requested)

    @property
    def url(self) -> str:
        """Where to open the view (http://host:port)."""
        return self.viewer.url

    @property
    def host(self) -> str:
        return self.viewer.host

    @property
    def port(self) -> int:
        return self.viewer.port

    @property
    def chosen(self) -> int:
        """Position in the train split of the camera chosen in the GUI."""
        return self._requested

    def on_state(self, step: int, metrics: dict[str, float], state: Checkpoint) -> None:
        """The trainer's ``on_state`` hook: render when due, refresh the text.

        Runs in the training thread between steps. A render is due at the first call, every
        ``config.every`` steps, at ``max_steps`` and at the first step after another camera is chosen.
        """
        chosen = self._requested
        total = int(state.train_config.get("max_steps", 0))
        due = self._shown != chosen or step % self.config.every == 0 or step == total
        render_s = None
        if due:
            start = time.perf_counter()
            self._show(step, chosen, state)
            render_s = time.perf_counter() - start
        now = time.monotonic()
        if due or now - self._text_time >= TEXT_INTERVAL_S:
            self._text_time = now
            last = f" · render of step {self.rendered[-1][0]}" if self.rendered else ""
            timing = f" in {render_s:.2f} s" if render_s is not None else ""
            self.text.content = (
                f"**step** {step:,} / {total:,} · **loss** {metrics.get('loss', float('nan')):.5f} · "
                f"**PSNR** {metrics.get('psnr', float('nan')):.2f} dB{last}{timing}"
            )

    def _show(self, step: int, chosen: int, state: Checkpoint) -> None:
        index = int(self.train_index[chosen])
        image = render_preview(state, index, self.config.max_side, self.config.chunk)
        if chosen != self._shown:
            self.truth.image = _resize(self._dataset.image(index), image.shape[1], image.shape[0])
            self._mark(chosen)
        self.image.image = image
        self.frustums[chosen].image = image
        self._shown = chosen
        self.rendered.append((step, index))

    def _mark(self, chosen: int) -> None:
        for k, handle in enumerate(self.frustums):
            handle.color = CHOSEN_COLOUR if k == chosen else FRUSTUM_COLOUR
            if k != chosen and handle.image is not None:
                handle.image = None

    def stop(self) -> None:
        """Stop the server and its threads."""
        self.viewer.stop()

    def __enter__(self) -> "LiveView":
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def start_live_view(
    dataset: Dataset, config: LiveViewConfig | None = None, label: str = "nerftwin: training"
) -> LiveView:
    """Serve a live view of training on ``dataset`` and return at once (the server runs in threads).

    Pass ``LiveView.on_state`` as the trainer's ``on_state`` and call ``stop`` when training ends
    (or use the view as a context manager).

    Raises:
        InputError: the data set has no training cameras, or ``config.camera`` is out of range.
        NotAvailableError: viser is not installed.
    """
    config = config or LiveViewConfig()
    train_index = np.asarray(dataset.split("train"), dtype=np.int64)
    if len(train_index) == 0:
        raise InputError("the data set has no training cameras to show")
    if config.camera >= len(train_index):
        raise InputError(f"view camera {config.camera} is out of range: the train split has {len(train_index)} cameras")
    viser = import_viser()
    server = viser.ViserServer(host=config.host, port=config.port, label=label, verbose=False)
    try:
        layers = SceneLayers()
        server.scene.set_up_direction("+z")
        centres = add_camera_frustums(server, dataset.cameras, dataset.image_paths, train_index, layers)
        layers.extent = float(np.ptp(centres, axis=0).max()) if len(centres) > 1 else 1.0
        return LiveView(Viewer(server=server, layers=layers, controls={}), dataset, train_index, config)
    except BaseException:
        server.stop()
        raise
