"""Isolate objects in a coloured point cloud: HSV backdrop removal, DBSCAN clustering, recovery."""
