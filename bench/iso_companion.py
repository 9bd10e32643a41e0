"""How fine the isosurface's error-estimate companion must be: `python -m bench.iso_companion`.

For the benchmark's two isosurfaces (CT bone, MRI skin; 128 x 128), the GL frame at d = 2 ... 1/8 voxel and
at d / r for r = 2, 4, 8 (no early termination, as the companion runs), against the reference renderer at
spacing / 32: prints |F(d) - F(d / r)| / |F(d) - reference| (RMSE over RGBA). 1 means the companion sees the
frame's whole error; a half-step companion misses the surface both frames step over (docs/accuracy.md,
"The error estimate"). A step over the service's sample limit is left out ("-").
"""

from __future__ import annotations

import dataclasses

import numpy as np

from bench.run import GLBench, load_bench
from bench.scenes import MRI_PATH, scene_of
from server.core.reference import render_reference
from server.errors import InvalidRequest
from server.render.plan import build_plan

DISTANCES = (2.0, 1.0, 0.5, 0.25, 0.125)
RATIOS = (2, 4, 8)


def rmse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean((a - b) ** 2)))


def main() -> int:
    _, scenes, volumes = load_bench(96, MRI_PATH, "ct_iso_bone,mri_iso_skin")
    gl = GLBench()
    print("| scene | " + " | ".join(f"d = {d:g}" for d in DISTANCES) + " |")
    print("| --- |" + " --- |" * len(DISTANCES))
    try:
        for bs in scenes:
            vol = volumes[bs.volume]
            h = min(vol.geometry.spacing)
            base = {**bs.scene, "width": 128, "height": 128, "format": "npy"}
            ref = render_reference(vol.data, vol.geometry, scene_of(base), step=h / 32)
            frames: dict[float, np.ndarray] = {}
            for d in sorted({d / r for d in DISTANCES for r in (1, *RATIOS)}):
                try:
                    plan = build_plan(scene_of({**base, "sample_distance": d * h}), vol, gl.settings)
                except InvalidRequest:  # over max_samples_per_ray
                    continue
                plan = dataclasses.replace(plan, termination=0.0)
                image, _ = gl.gl.call(lambda ctx, plan=plan: gl.renderer.render(vol, plan), timeout=600)
                frames[d] = image.astype(np.float64)
            cells = []
            for d in DISTANCES:
                true = rmse(frames[d], ref)
                cells.append(" / ".join(f"{rmse(frames[d], frames[d / r]) / true:.2f}" if d / r in frames
                                        else "-" for r in RATIOS))
            print(f"| {bs.name} | " + " | ".join(cells) + " |", flush=True)
    finally:
        gl.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
