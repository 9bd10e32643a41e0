"""Speed-vs-error benchmark of the GL renderer against the float64 reference renderer.

`voxcast-bench` (or `python -m bench`) renders a fixed set of scenes — a synthetic CT-like head
phantom and the real Colin27 MRI head embedded in the service (server/demo/) — in composite (unshaded and shaded), MIP and
isosurface modes, sweeping sample_distance, pre-integration and jitter (composite) and samples_per_pixel.
For each point it measures the warm GL render time (median of several frames) and the error against the
converged reference image (server/core/reference.py, same scene and sub-pixel pattern): RMSE and max abs
over the float RGBA output. It prints a table and writes results.json and speed_vs_error.png (matplotlib,
the `bench` extra; plot.py) with the service's default setting marked; docs/accuracy.md reads it.
"""

from bench.run import main

__all__ = ["main"]
