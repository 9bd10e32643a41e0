"""Shadows' cost and error (issue 19): each bench scene with a directional light, without and with
`shadows`, timed on the GL renderer and compared with the float64 reference.

    python -m bench.shadows [--size 64] [--ct-size 48] [--scenes ct_composite_shaded,...]

Prints a table and writes results.json / results.md under --out. The light is oblique (from the upper
front left); "without" is the same light with shadows off, so the ratio is the shadow rays' cost alone.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np

from bench.run import GLBench, errors, load_bench
from bench.scenes import MRI_PATH, scene_of
from server.core.reference import render_reference

LIGHT = [0.5, 0.4, -1.0]  # travels down and towards +x, +y
SCENES = ("ct_composite_shaded", "ct_iso_bone", "mri_composite_shaded", "mri_iso_skin")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="voxcast-bench-shadows", description=__doc__.split("\n\n")[0])
    p.add_argument("--size", type=int, default=64, help="image width and height")
    p.add_argument("--ct-size", type=int, default=48)
    p.add_argument("--repeats", type=int, default=3, help="timed warm frames per point (median)")
    p.add_argument("--ref-voxel-fraction", type=float, default=4.0, help="reference step = spacing / this")
    p.add_argument("--scenes", default=",".join(SCENES[:2]), help="comma-separated bench scene names")
    p.add_argument("--mri", type=Path, default=MRI_PATH)
    p.add_argument("--out", type=Path, default=Path("bench-shadows"))
    args = p.parse_args(argv)

    _, scenes, volumes = load_bench(args.ct_size, args.mri)
    by_name = {s.name: s for s in scenes}
    rows = []
    bench = GLBench()
    try:
        from server.render.plan import build_plan

        for name in args.scenes.split(","):
            if name not in by_name:
                continue
            vol = volumes[by_name[name].volume]
            body = {**by_name[name].scene, "width": args.size, "height": args.size}
            times, errs = {}, {}
            step = min(vol.geometry.spacing) / args.ref_voxel_fraction
            for key, shadows in (("light", False), ("shadows", True)):
                sc = scene_of({**body, "light": {"direction": LIGHT, "shadows": shadows}})
                plan = build_plan(sc, vol, bench.settings)
                image, _, ms = bench.frames(vol, plan, args.repeats)
                times[key] = statistics.median(ms)
                t = time.perf_counter()
                ref = render_reference(vol.data, vol.geometry, sc, step=step)
                errs[key] = errors(image.astype(np.float64), ref)
            variant = bench.gl.call(lambda ctx, plan=plan: bench.renderer.draw(vol, plan).variant)
            row = {"scene": name, "variant": variant, "light_ms": times["light"],
                   "shadows_ms": times["shadows"], "ratio": times["shadows"] / times["light"],
                   **errs["shadows"],
                   "light_rmse": errs["light"]["rmse"], "light_max_abs": errs["light"]["max_abs"],
                   "reference_s": time.perf_counter() - t}
            rows.append(row)
            print(f"{name:24s} {row['light_ms']:8.1f} ms {row['shadows_ms']:8.1f} ms  x{row['ratio']:.2f}  "
                  f"rmse {row['rmse']:.2e}  max {row['max_abs']:.2e}  (no shadows: {row['light_rmse']:.2e}, "
                  f"{row['light_max_abs']:.2e}; {variant}; reference "
                  f"{row['reference_s']:.0f} s)", flush=True)
        device = bench.device
    finally:
        bench.close()
    args.out.mkdir(parents=True, exist_ok=True)
    meta = {"size": args.size, "ct_size": args.ct_size, "repeats": args.repeats, "device": device,
            "light": LIGHT, "ref_voxel_fraction": args.ref_voxel_fraction}
    (args.out / "results.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    lines = [f"{args.size}x{args.size} frames on {device}; median of {args.repeats} warm frames; light "
             f"{LIGHT}; error of the shadowed frame against the reference at spacing / "
             f"{args.ref_voxel_fraction:g}", "",
             "| scene | light, no shadows | shadows | ratio | RMSE, max (shadows) | RMSE, max (no shadows) |",
             "| --- | ---: | ---: | ---: | ---: | ---: |"]
    lines += [f"| {r['scene']} | {r['light_ms']:.1f} ms | {r['shadows_ms']:.1f} ms | {r['ratio']:.2f} | "
              f"{r['rmse']:.1e}, {r['max_abs']:.1e} | {r['light_rmse']:.1e}, {r['light_max_abs']:.1e} |"
              for r in rows]
    (args.out / "results.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
