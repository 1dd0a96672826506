"""Start the browser viewer (viser) of a run folder; bound to 127.0.0.1 unless told otherwise."""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

from nerftwin.errors import InputError, NotAvailableError
from nerftwin.report.run_folder import RunFolder
from nerftwin.viewer.config import DEFAULT_HOST, ViewerConfig
from nerftwin.viewer.scene import SceneLayers, add_layer_controls, populate_scene


def import_viser() -> Any:
    """The viser module.

    Raises:
        NotAvailableError: viser is not installed (it is the optional ``viewer`` extra).
    """
    try:
        import viser
    except ImportError as exc:
        raise NotAvailableError(
            f"the viewer needs viser, which is not installed ({exc}); install it with: pip install 'nerftwin[viewer]'"
        ) from exc
    return viser


@dataclass
class Viewer:
    """A running viewer: the viser server, what its scene holds, and where to open it."""

    server: Any
    layers: SceneLayers
    controls: dict[str, Any]

    @property
    def host(self) -> str:
        return str(self.server.get_host())

    @property
    def port(self) -> int:
        return int(self.server.get_port())

    @property
    def url(self) -> str:
        host = self.host
        shown = "127.0.0.1" if host in ("0.0.0.0", "") else (f"[{host}]" if ":" in host else host)
        return f"http://{shown}:{self.port}"

    def stop(self) -> None:
        """Stop the server and its threads."""
        self.server.stop()


def start_viewer(
    out_dir: str | os.PathLike[str], host: str = DEFAULT_HOST, port: int = 8080, config: ViewerConfig | None = None
) -> Viewer:
    """Serve the run folder ``out_dir`` in the browser and return at once (the server runs in threads).

    ``port`` 0 picks a free port; a busy port is replaced by the next free one (see ``Viewer.port``).

    Raises:
        InputError: the folder does not exist or holds nothing to show.
        NotAvailableError: viser is not installed.
    """
    run = RunFolder.open(out_dir)
    viser = import_viser()
    server = viser.ViserServer(host=host, port=port, label=f"nerftwin: {run.root.resolve().name}", verbose=False)
    try:
        layers = populate_scene(server, run, config)
        if not layers.names:
            raise InputError(
                f"nothing to show in {run.root}: no transforms.json, sparse_pc.ply, cloud.ply, objects/ or meshes"
            )
        controls = add_layer_controls(server, layers)
    except BaseException:
        server.stop()
        raise
    return Viewer(server=server, layers=layers, controls=controls)
