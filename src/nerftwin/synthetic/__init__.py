"""Procedural scenes with exact ground truth (geometry, labels, poses), rendered by nerftwin itself."""

from nerftwin.synthetic.scenes import SCENES, build_scene, camera_path
from nerftwin.synthetic.writer import write_synthetic

__all__ = ["SCENES", "build_scene", "camera_path", "write_synthetic"]
