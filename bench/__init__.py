"""The measurement tools of voxcast, kept outside the service package (which never imports them).

- `voxcast-bench` (`python -m bench`, run.py): the speed-vs-error benchmark, its `--fps` (fps.py) and
  `--peer` (peer.py, peer_run.py: VTK at equal error) variants;
- `voxcast-load` (load.py): concurrent clients against a running service;
- `python -m bench.frame_timing`: frame times on the demo head; `python -m bench.texture_filter`: the
  driver's texture-filter precision;
- service.py: runs a real `voxcast serve` process (for load.py and the tests).

The speed-vs-error benchmark renders a fixed set of scenes — a synthetic CT-like head phantom and the real
Colin27 MRI head embedded in the service (server/demo/) — in composite (unshaded and shaded), MIP and
isosurface modes, sweeping sample_distance, pre-integration and jitter (composite) and samples_per_pixel.
For each point it measures the warm GL render time (median of several frames) and the error against the
converged reference image (server/core/reference.py, same scene and sub-pixel pattern): RMSE and max abs
over the float RGBA output. It prints a table and writes results.json and speed_vs_error.png (matplotlib,
the `bench` extra; plot.py) with the service's default setting marked; docs/accuracy.md reads it.
"""

from bench.run import main

__all__ = ["main"]
