"""Warm frame time of benchmark scenes in wall AND process-CPU milliseconds: `python -m bench.frame_cpu
ct_composite_shaded,mri_composite,ct_mip 6`.

For before/after comparisons on a shared machine: the process's CPU time (llvmpipe's threads included)
is far less disturbed by other processes than wall time, which mostly measures the queue for the cores.
Renders each scene at 256 x 256 (the CT phantom at 128: 128 x 128 x 96 int16; the embedded Colin27 MRI),
two warm-up frames, then `repeats` frames; prints one line: scene, median wall ms, median CPU ms, per scene.
Run it from each tree to compare (docs/performance.md, "The render-path refactor").
"""

from __future__ import annotations

import statistics
import sys
import time

from bench.run import GLBench, load_bench
from bench.scenes import MRI_PATH, scene_of
from server.render.plan import build_plan


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    names = argv[0] if argv else "ct_composite_shaded,mri_composite,ct_mip"
    repeats = int(argv[1]) if len(argv) > 1 else 6
    _, scenes, volumes = load_bench(128, MRI_PATH, names)
    gl = GLBench()
    out = []
    try:
        for bs in scenes:
            vol = volumes[bs.volume]
            plan = build_plan(scene_of({**bs.scene, "width": 256, "height": 256, "format": "png"}), vol,
                              gl.settings)

            def frame(vol=vol, plan=plan) -> tuple[float, float]:
                c, t = time.process_time(), time.perf_counter()
                gl.gl.call(lambda ctx: gl.renderer.render(vol, plan), timeout=600)
                return (time.perf_counter() - t) * 1e3, (time.process_time() - c) * 1e3

            frame(), frame()
            res = [frame() for _ in range(repeats)]
            out.append(f"{bs.name} {statistics.median(r[0] for r in res):.1f} "
                       f"{statistics.median(r[1] for r in res):.1f}")
    finally:
        gl.close()
    print(" | ".join(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
