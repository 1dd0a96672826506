"""The in-memory scene: cameras, the data set and ray generation."""
