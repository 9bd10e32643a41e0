"""`voxcast-bench --fps`: warm frames per second of every benchmark scene, still and interactive, on each
of the ray march's shader stages.

The GPU-host check of issues #8 and #20 (1024x1024 frames of a 512^3-class volume; on a CPU host it runs
the same, slowly): the CT-like phantom at `--ct-size` (default 512: 512 x 512 x 384 int16; `--ct-depth`
512 makes it 512^3) and the real MRI (the embedded Colin27 head, server/demo/ch2.nii.gz), each benchmark
scene at its service defaults (`sample_distance` null) in `quality` "still" and "interactive", `--size` x
`--size` pixels (default 1024). `--march fragment,compute` times both stages (VOXCAST_MARCH) in one run:
one renderer per stage on the same GL context, their frames interleaved (A B A B) so that a clock or a
neighbour's load changes both alike. Per point and stage: the first frame (texture upload, brick grids,
corner texture, TF tables) and the median of `--repeats` warm frames of the renderer (draw + read-back,
as the service runs it; no encoding), with the process's CPU time per warm frame beside it (on a CPU
host the honest figure when others share the machine). Prints a table, whether the goal (>= 60 frames/s
still, composite shaded, at 1024x1024) is met per stage, the compute stage's speed over the fragment
stage's (geometric mean over the scenes), and writes fps.json with the GL device's vendor,
renderer and version strings (on NVIDIA the version names the driver).
"""

from __future__ import annotations

import json
import math
import statistics
import time

from bench.scenes import scene_of

GOAL_FPS = 60.0  # issue #20: still frames of the shaded composite at 1024x1024 of a 512^3 volume
GOAL_SCENE = "ct_composite_shaded"


def run_fps(args) -> int:
    from bench.run import GLBench, load_bench
    from server.render.binding import MARCHES
    from server.render.plan import build_plan

    size = args.size or 1024
    marches = tuple(m for m in (args.march or "fragment").split(",") if m)
    bad = [m for m in marches if m not in MARCHES]
    if bad or not marches:
        raise SystemExit(f"--march: {','.join(bad) or '(none)'} is not one of {', '.join(MARCHES)}")
    t = time.perf_counter()
    vols, scenes, volumes = load_bench(args.ct_size, args.mri, args.scenes, ct_depth=args.ct_depth)
    print(f"volumes ready in {time.perf_counter() - t:.0f} s: "
          + ", ".join(f"{k} {list(v.data.shape[::-1])} {v.data.dtype}" for k, v in vols.items()), flush=True)
    gl = GLBench(marches)
    keys = ("GL_VENDOR", "GL_RENDERER", "GL_VERSION")
    info = gl.gl.call(lambda ctx: {k: ctx.info.get(k, "?") for k in keys})
    print(f"GL: {info['GL_VENDOR']} / {info['GL_RENDERER']} / {info['GL_VERSION']}; {size}x{size}, "
          f"{args.repeats} warm frames a point, marches {', '.join(marches)} interleaved", flush=True)
    head = f"{'scene':22} {'quality':12} {'step':>7}"
    for m in marches:
        head += f" | {m[:4] + ' first':>10} {'warm ms':>8} {'cpu ms':>8} {'fps':>7}"
    if len(marches) == 2:
        head += f" | {marches[0][:4]}/{marches[1][:4]}"
    print(head)
    rows = []
    try:
        for bs in scenes:
            vol = volumes[bs.volume]
            for quality in ("still", "interactive"):
                scene = scene_of({**bs.scene, "width": size, "height": size, "format": "png",
                                  "quality": quality})
                plan = build_plan(scene, vol, gl.settings)
                timed = gl.interleaved(vol, plan, marches, args.repeats)
                line = f"{bs.name:22} {quality:12} {plan.sample_distance:7.3g}"
                medians = []
                for m in marches:
                    first, warm, cpu = timed[m]
                    ms = statistics.median(warm)
                    medians.append(ms)
                    rows.append({"scene": bs.name, "volume": bs.volume, "dims": list(vol.dims),
                                 "quality": quality, "march": m, "width": size, "height": size,
                                 "sample_distance": plan.sample_distance, "first_ms": first, "warm_ms": warm,
                                 "median_ms": ms, "fps": 1e3 / ms, "cpu_ms": cpu,
                                 "median_cpu_ms": statistics.median(cpu)})
                    line += f" | {first:10.1f} {ms:8.1f} {statistics.median(cpu):8.1f} {1e3 / ms:7.1f}"
                if len(medians) == 2:
                    line += f" | {medians[0] / medians[1]:9.2f}"
                print(line, flush=True)
    finally:
        gl.close()
    goal = {}
    for m in marches:
        row = next((r for r in rows
                    if r["scene"] == GOAL_SCENE and r["quality"] == "still" and r["march"] == m), None)
        if row is not None:
            goal[m] = {"fps": row["fps"], "met": row["fps"] >= GOAL_FPS and size >= 1024}
            verdict = "met" if goal[m]["met"] else "NOT met" if size >= 1024 else "n/a below 1024x1024"
            print(f"goal (>= {GOAL_FPS:.0f} frames/s, {GOAL_SCENE} still at 1024x1024): {m} "
                  f"{row['fps']:.1f} frames/s at {size}x{size}: {verdict}")
    speedup = {}
    if set(marches) == {"fragment", "compute"}:  # which path this host should run (VOXCAST_MARCH)
        for quality in ("still", "interactive"):
            ms = {(r["scene"], r["march"]): r["median_ms"] for r in rows if r["quality"] == quality}
            ratios = [ms[(s, "fragment")] / ms[(s, "compute")] for s, m in ms if m == "fragment"]
            speedup[quality] = math.exp(statistics.fmean(math.log(x) for x in ratios))
        print("compute path's speed over the fragment path's (geometric mean over scenes): "
              + ", ".join(f"{q} {x:.2f}x" for q, x in speedup.items())
              + f"; the faster here: {'compute' if speedup['still'] > 1 else 'fragment'} (VOXCAST_MARCH)")
    args.out.mkdir(parents=True, exist_ok=True)
    meta = {"speedup_compute_over_fragment": speedup,
            "gl_vendor": info["GL_VENDOR"], "gl_renderer": info["GL_RENDERER"],
            "gl_version": info["GL_VERSION"], "size": size, "repeats": args.repeats, "marches": list(marches),
            "goal": goal,
            "volumes": {k: list(v.data.shape[::-1]) for k, v in vols.items()}}
    (args.out / "fps.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    print(f"wrote {args.out / 'fps.json'}")
    return 0
