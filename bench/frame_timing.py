"""Frame times of the GL renderer on the demo head: `python -m bench.frame_timing [size] [modes]`.

Renders the embedded Colin27 head (181 x 217 x 181 uint8, 1 mm) from a fixed camera at size x size
pixels (default 512) with the default sample distance, and prints per mode the first frame (texture
upload + shader JIT included), the median of the warm frames, and the samples per second that implies
(samples counted in float64 from the exact chord lengths: an upper bound, since composite stops early at
T < 1e-4, bricks are skipped and an isosurface stops at its hit). A quick,
reproducible number to compare drivers and changes with; the speed-vs-error benchmark is bench/run.py.
"""

from __future__ import annotations

import os
import statistics
import sys
from importlib import resources
from pathlib import Path

import numpy as np

from bench.scenes import scene_of
from server.config import Settings
from server.core.camera import basis_of, image_rays
from server.core.scene import Scene
from server.render.gl_thread import GLThread
from server.render.plan import build_plan
from server.render.renderer import Renderer
from server.volumes.model import Volume, normalize_array, validate_geometry

TF = {
    "color": [[0, 0, 0, 0], [40, 0.8, 0.5, 0.4], [120, 1, 0.9, 0.8], [255, 1, 1, 1]],
    "opacity": [[0, 0], [30, 0], [60, 0.05], [120, 0.3], [255, 0.8]],
}
MODES = {
    "composite": {},
    "composite+shading": {"shading": {}},
    "mip": {"mode": "mip"},
    "average": {"mode": "average"},
    "isosurface+shading": {"mode": "isosurface", "iso_value": 60, "shading": {}},
}


def demo_volume() -> Volume:
    from server.volumes.readers import read_volume

    with resources.as_file(resources.files("server") / "demo" / "ch2.nii.gz") as path:
        loaded = read_volume(Path(path), "ch2.nii.gz", {})
    geometry = validate_geometry(loaded.spacing, loaded.origin, loaded.direction)
    return Volume("demo", "ch2", normalize_array(loaded.data), geometry)


def samples_in_frame(vol: Volume, sc: Scene, d: float) -> int:
    o, u = image_rays(basis_of(sc.camera), sc.width, sc.height)
    g = vol.geometry
    oi, di = g.world_to_index(o), u @ np.linalg.inv(g.index_to_world_matrix()[:3, :3]).T
    hi = np.asarray(vol.dims, dtype=np.float64) - 1
    with np.errstate(divide="ignore", invalid="ignore"):
        ta, tb = (0 - oi) / di, (hi - oi) / di
    t0 = np.maximum(np.nanmax(np.minimum(ta, tb), axis=-1), 0)
    t1 = np.nanmin(np.maximum(ta, tb), axis=-1)
    hit = t1 >= t0
    return int(np.sum(np.ceil((t1 - t0)[hit] / d) + 1))


def main(argv: list[str]) -> None:
    size = int(argv[0]) if argv else 512
    modes = argv[1].split(",") if len(argv) > 1 else list(MODES)
    vol = demo_volume()
    lo, hi = vol.world_bounds()
    c = (lo + hi) / 2
    cam = {"position": (c + [0, -420, 60]).tolist(), "target": c.tolist(), "up": [0, 0, 1], "fov_deg": 30}
    gl = GLThread()
    gl.start()
    out = os.environ.get("VOXCAST_TIMING_PNG_DIR")  # set it to keep the frames as PNG files
    try:
        renderer = gl.call(lambda ctx: Renderer(ctx, Settings(demo_volume=False)))
        print(
            f"{gl.info['gl_renderer']} | {gl.info['gl_version']}; {size}x{size}; "
            f"all shader variants compiled in {renderer.compile_seconds:.2f} s"
        )
        for name in modes:
            sc = scene_of(
                {"width": size, "height": size, "camera": cam, "transfer_function": TF, **MODES[name]}
            )
            plan = build_plan(sc, vol, renderer.settings)
            frames = [gl.call(lambda ctx, plan=plan: renderer.render(vol, plan)) for _ in range(4)]
            times = [ms for _, ms in frames]
            if out:
                from server.api.encode import encode

                Path(out, f"{name}.png").write_bytes(encode(frames[-1][0], "png")[0])
            warm = statistics.median(times[1:])
            n = samples_in_frame(vol, sc, plan.sample_distance)
            print(
                f"{name:20s} d={plan.sample_distance:g}  first {times[0]:7.0f} ms  warm median {warm:7.0f} "
                f"ms  {n / 1e6:6.1f} M chord samples -> {n / warm / 1e3:6.1f} M/s  (load "
                f"{os.getloadavg()[0]:.1f})",
                flush=True,
            )
        gl.call(lambda ctx: renderer.release())
    finally:
        gl.stop()


if __name__ == "__main__":
    main(sys.argv[1:])
