"""Warm frame time of benchmark scenes in wall AND process-CPU milliseconds: `python -m bench.frame_cpu
ct_composite_shaded,mri_composite,ct_mip 6 [true,false]`.

For before/after comparisons on a shared machine: the process's CPU time (llvmpipe's threads included)
is far less disturbed by other processes than wall time, which mostly measures the queue for the cores.
Renders each scene at 256 x 256 (the CT phantom at 128: 128 x 128 x 96 int16; the embedded Colin27 MRI),
two warm-up frames, then `repeats` frames; prints one line: scene, median wall ms, median CPU ms, per scene.
Run it from each tree to compare (docs/performance.md, "The render-path refactor"; it only needs
bench.run's GLBench and load_bench, so a copy runs in older trees too). The optional third argument
renders each scene once per `preintegration` value given (true, false, null), `scene/pre=<value>` in the
output: the integrators side by side, each its own control. A fourth argument `alternate` renders those
frames in turn (one of each value, repeated) and adds the median per-round ratio of the first value's CPU
time to each other's (`scene cpu true/false 1.58`): the machine's load moves both alike, so the ratio is
far steadier than either time on a shared machine.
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
    words = argv[2].split(",") if len(argv) > 2 else [None]  # None: the scene's own (no override)
    alternate = len(argv) > 3 and argv[3] == "alternate"
    _, scenes, volumes = load_bench(128, MRI_PATH, names)
    gl = GLBench()
    out = []
    try:
        for bs in scenes:
            vol = volumes[bs.volume]
            frames = []
            for word in words:
                body = {**bs.scene, "width": 256, "height": 256, "format": "png"}
                if word is not None:
                    body["preintegration"] = {"true": True, "false": False, "null": None}[word]
                plan = build_plan(scene_of(body), vol, gl.settings)

                def frame(vol=vol, plan=plan) -> tuple[float, float]:
                    c, t = time.process_time(), time.perf_counter()
                    gl.gl.call(lambda ctx: gl.renderer.render(vol, plan), timeout=600)
                    return (time.perf_counter() - t) * 1e3, (time.process_time() - c) * 1e3

                frames.append(frame)
            if alternate:
                for frame in frames:
                    frame(), frame()
                rounds = [[frame() for frame in frames] for _ in range(repeats)]
                per_word = [[r[i] for r in rounds] for i in range(len(words))]
            else:
                per_word = []
                for frame in frames:
                    frame(), frame()
                    per_word.append([frame() for _ in range(repeats)])
            for word, res in zip(words, per_word):
                name = bs.name if word is None else f"{bs.name}/pre={word}"
                out.append(f"{name} {statistics.median(r[0] for r in res):.1f} "
                           f"{statistics.median(r[1] for r in res):.1f}")
            if alternate:
                for i in range(1, len(words)):
                    ratio = statistics.median(r[0][1] / r[i][1] for r in rounds)
                    out.append(f"{bs.name} cpu {words[0]}/{words[i]} {ratio:.3f}")
    finally:
        gl.close()
    print(" | ".join(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
