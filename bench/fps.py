"""`voxcast-bench --fps`: warm frames per second of every benchmark scene, still and interactive.

The GPU-host check of issue #8 (1024x1024 frames of a 512^3-class volume; on a CPU host it runs the same,
slowly): the CT-like phantom at `--ct-size` (default 512: 512 x 512 x 384 int16) and the real MRI (the
embedded Colin27 head), each benchmark scene at its service defaults (`sample_distance` null) in `quality`
"still" and "interactive", `--size` x `--size` pixels (default 1024). Per point: the first frame (texture
upload, brick grids, corner texture, TF tables) and the median of `--repeats` warm frames of the renderer
(draw + read-back, as the service runs it; no encoding). Prints a table and writes fps.json with the GL
device's vendor and renderer strings.
"""

from __future__ import annotations

import json
import statistics
import time

from bench.scenes import scene_of


def run_fps(args) -> int:
    from bench.run import GLBench, load_bench
    from server.render.plan import build_plan

    size = args.size or 1024
    t = time.perf_counter()
    vols, scenes, volumes = load_bench(args.ct_size, args.mri, args.scenes)
    print(f"volumes ready in {time.perf_counter() - t:.0f} s: "
          + ", ".join(f"{k} {list(v.data.shape[::-1])} {v.data.dtype}" for k, v in vols.items()), flush=True)
    gl = GLBench()
    vendor = gl.gl.call(lambda ctx: ctx.info.get("GL_VENDOR", "?"))
    print(f"GL: {vendor} / {gl.device}; {size}x{size}, {args.repeats} warm frames a point", flush=True)
    print(f"{'scene':22} {'quality':12} {'first ms':>9} {'warm ms':>9} {'fps':>7} {'step':>7}")
    rows = []
    try:
        for bs in scenes:
            vol = volumes[bs.volume]
            for quality in ("still", "interactive"):
                scene = scene_of({**bs.scene, "width": size, "height": size, "format": "png",
                                              "quality": quality})
                plan = build_plan(scene, vol, gl.settings)
                _, first, warm = gl.frames(vol, plan, args.repeats)
                ms = statistics.median(warm)
                row = {"scene": bs.name, "volume": bs.volume, "dims": list(vol.dims), "quality": quality,
                       "width": size, "height": size, "sample_distance": plan.sample_distance,
                       "first_ms": first, "warm_ms": warm, "median_ms": ms, "fps": 1e3 / ms}
                rows.append(row)
                print(f"{bs.name:22} {quality:12} {first:9.1f} {ms:9.1f} {1e3 / ms:7.1f} "
                      f"{plan.sample_distance:7.3g}", flush=True)
    finally:
        gl.close()
    args.out.mkdir(parents=True, exist_ok=True)
    meta = {"gl_vendor": vendor, "gl_renderer": gl.device, "size": size, "repeats": args.repeats,
            "volumes": {k: list(v.data.shape[::-1]) for k, v in vols.items()}}
    (args.out / "fps.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    print(f"wrote {args.out / 'fps.json'}")
    return 0
