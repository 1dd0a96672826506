"""Browser viewer of a run folder (viser): cameras, point clouds, objects and meshes."""
