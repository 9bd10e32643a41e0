"""The error a light-transmittance volume would have (issue 19), measured without building it: the float64
reference renders with a `Shadow` whose T_L is the trilinear interpolation of its own exact T_L at the
voxels (or on a grid `--factor` times finer per axis), against the exact reference. So the figures are
the volume's interpolation error alone (a GPU volume in float16 would add ~5e-4).

    python -m bench.light_volume [--bench-scenes ct_composite_shaded]

Prints, for the two-blob scene of bench/shadow_scenes.py under each light, the opacity-1 plate (farther
than a voxel from its shadow's edges) and the given bench scenes (64x64), RMSE and max.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from bench.run import errors, load_bench
from bench.scenes import MRI_PATH, scene_of
from bench.shadow_scenes import BLOB_CAM, LIGHTS, SHADING, SMOOTH_TF, N, two_blobs
from server.core import reference_shadow
from server.core.reference import render_reference
from server.core.reference_rays import camera_rays
from server.volumes.model import Geometry

EXACT = reference_shadow.Shadow.transmittance


def trilinear(grid: np.ndarray, p: np.ndarray) -> np.ndarray:
    """grid (nz, ny, nx) at index points p (..., 3) = (x, y, z), clamped into the grid."""
    hi = np.array(grid.shape[::-1]) - 1
    q = np.clip(p, 0, hi)
    i0 = np.minimum(np.floor(q).astype(np.int64), np.maximum(hi - 1, 0))
    f = q - i0
    out = np.zeros(p.shape[:-1])
    for dz in (0, 1):
        for dy in (0, 1):
            for dx in (0, 1):
                w = ((f[..., 0] if dx else 1 - f[..., 0]) * (f[..., 1] if dy else 1 - f[..., 1])
                     * (f[..., 2] if dz else 1 - f[..., 2]))
                out += w * grid[i0[..., 2] + dz, i0[..., 1] + dy, i0[..., 0] + dx]
    return out


def with_light_volume(data, geometry, scene, step, factor=1):
    """The reference frame with T_L read from a light volume `factor` times finer than the voxels."""
    nz, ny, nx = data.shape

    def transmittance(self, p):
        if not hasattr(self, "_grid"):
            z, y, x = np.mgrid[0:(nz - 1) * factor + 1, 0:(ny - 1) * factor + 1, 0:(nx - 1) * factor + 1]
            self._grid = EXACT(self, np.stack([x, y, z], -1) / factor)
        return trilinear(self._grid, p * factor)

    reference_shadow.Shadow.transmittance = transmittance
    try:
        return render_reference(data, geometry, scene, step=step)
    finally:
        reference_shadow.Shadow.transmittance = EXACT


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="voxcast-bench-light-volume", description=__doc__.split("\n\n")[0])
    p.add_argument("--bench-scenes", default="ct_composite_shaded", help="comma-separated; '' for none")
    args = p.parse_args(argv)
    kw = dict(width=32, height=32, camera=BLOB_CAM, transfer_function=SMOOTH_TF, shading=SHADING,
              format="npy")
    data = two_blobs().astype(np.float64)
    print("| scene | light volume | RMSE | max |\n| --- | --- | ---: | ---: |")
    for name, light in LIGHTS.items():
        sc = scene_of({**kw, "light": {"direction": light, "shadows": True}})
        exact = render_reference(data, Geometry(), sc, step=0.05)
        for factor in (1, 2):
            e = errors(with_light_volume(data, Geometry(), sc, 0.05, factor), exact)
            print(f"| blobs, {name} | {factor}x | {e['rmse']:.1e} | {e['max_abs']:.1e} |", flush=True)
    plate = np.full((N, N, N), 100.0)
    k, _j, i = np.mgrid[0:N, 0:N, 0:N]
    plate[(k >= 7) & (k <= 9) & (i >= 3) & (i <= 6)] = 1000
    cam = {"position": [5.5, -30, 3.0], "target": [5.5, 5.5, 3.0], "up": [0, 0, 1],
           "projection": "orthographic", "ortho_height": 6.0}
    sc = scene_of({"width": 24, "height": 12, "camera": cam, "shading": SHADING, "format": "npy",
                   "transfer_function": {"color": [[0, 0.9, 0.9, 0.9]],
                                         "opacity": [[0, 0.1], [500, 0.1], [500, 1.0]]},
                   "light": {"direction": [0.0, 0.0, -1.0], "shadows": True}})
    exact = render_reference(plate, Geometry(), sc, step=0.05)
    rows, cols = np.meshgrid(np.arange(sc.height), np.arange(sc.width), indexing="ij")
    x = camera_rays(sc, rows.ravel(), cols.ravel())[0][:, 0].reshape(sc.height, sc.width)
    far = ((np.abs(x - 4.5) > 2.5) | (np.abs(x - 4.5) < 0.5)) & (exact[..., 3] > 0.05)
    e = np.abs(with_light_volume(plate, Geometry(), sc, 0.05) - exact)[far]
    print(f"| opacity-1 plate, > 1 voxel from the shadow's edges | 1x | {np.sqrt(np.mean(e**2)):.1e} | "
          f"{e.max():.1e} |", flush=True)
    names = [n for n in args.bench_scenes.split(",") if n]
    if names:
        _, scenes, volumes = load_bench(48, MRI_PATH)
        by_name = {s.name: s for s in scenes}
        for name in names:
            vol = volumes[by_name[name].volume]
            sc = scene_of({**by_name[name].scene, "width": 64, "height": 64, "format": "npy",
                           "light": {"direction": [0.5, 0.4, -1.0], "shadows": True}})
            step = min(vol.geometry.spacing) / 8
            t = time.perf_counter()
            exact = render_reference(vol.data, vol.geometry, sc, step=step)
            e = errors(with_light_volume(vol.data, vol.geometry, sc, step), exact)
            print(f"| {name} (64x64) | 1x | {e['rmse']:.1e} | {e['max_abs']:.1e} |  "
                  f"({time.perf_counter() - t:.0f} s)", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
