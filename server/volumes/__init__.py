"""The voxel model, its on-disk store and the format readers (pure NumPy; no GL here)."""
