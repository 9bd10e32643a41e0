"""Which step the shadow rays need (issue 19): the two-blob scene of tests/gl/test_shadows.py rendered
with the primary sample distance d and the shadow rays' step f * d, against the float64 reference.

    python -m bench.shadow_step

Prints, per light, d and f: the error of the shadow term alone ((GL shadowed - GL unshadowed) against the
same difference of the reference) and of the whole shadowed frame, RMSE and max, and the frame times.
"""

from __future__ import annotations

import dataclasses
import tempfile
import time
from pathlib import Path

import numpy as np

from server.config import Settings
from server.core.reference import render_reference
from server.render.gl_thread import GLThread
from server.render.plan import build_plan
from server.render.renderer import Renderer
from tests.gl.helpers import scene, volume
from tests.gl.test_shadows import BLOB_CAM, LIGHTS, SHADING, SMOOTH_TF, two_blobs


def main() -> int:
    settings = Settings(data_dir=Path(tempfile.mkdtemp(prefix="voxcast-bench-")), demo_volume=False)
    gl = GLThread(queue_size=4, device_index=settings.gl_device)
    gl.start()
    renderer = gl.call(lambda ctx: Renderer(ctx, settings), timeout=300)
    vol = volume(two_blobs())

    def frame(sc, factor=1.0):
        plan = build_plan(sc, vol, settings)
        if plan.shadow_step is not None:
            plan = dataclasses.replace(plan, shadow_step=plan.sample_distance * factor)
        t = time.perf_counter()
        image, _ = gl.call(lambda ctx: renderer.render(vol, plan), timeout=300)
        return image.astype(np.float64), (time.perf_counter() - t) * 1e3

    try:
        print("| light | sample distance | shadow step | term RMSE | term max | frame RMSE | frame max | ms "
              "(no shadows) | ms |")
        print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
        for name, light in LIGHTS.items():
            kw = dict(width=32, height=32, camera=BLOB_CAM, transfer_function=SMOOTH_TF, shading=SHADING)
            for d in (None, 0.25, 0.1):
                plain = scene(**kw, light={"direction": light}, sample_distance=d)
                lit = scene(**kw, light={"direction": light, "shadows": True}, sample_distance=d)
                r0 = render_reference(vol.data, vol.geometry, plain, step=0.05)
                r1 = render_reference(vol.data, vol.geometry, lit, step=0.05)
                g0, t0 = frame(plain)
                for f in (1.0, 0.5, 0.25):
                    g1, t1 = frame(lit, f)
                    term, whole = np.abs((g1 - g0) - (r1 - r0)), np.abs(g1 - r1)
                    print(f"| {name} | {d or 'default (0.5)'} | {f:g} d | {np.sqrt(np.mean(term**2)):.1e} | "
                          f"{term.max():.1e} | {np.sqrt(np.mean(whole**2)):.1e} | {whole.max():.1e} | "
                          f"{t0:.0f} | {t1:.0f} |", flush=True)
    finally:
        gl.call(lambda ctx: renderer.release())
        gl.stop()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
