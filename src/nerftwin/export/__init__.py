"""Geometry out of a trained field: point clouds, density grids, meshes."""
