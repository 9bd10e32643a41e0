"""Which steps shadows need (issue 19): the two-blob scene of bench/shadow_scenes.py rendered with the
primary sample distance d and the shadow rays' own step s, against the float64 reference.

    python -m bench.shadow_step [--out bench-shadow-step]

Prints, per light, d and s: the error of the shadow term alone ((GL shadowed - GL unshadowed) against the
same difference of the reference), of the whole shadowed frame and of the unshadowed frame at the same d
(RMSE and max), and the median warm frame time. `d = default` is what the service picks for a shadowed
composite (server/render/plan.py, SHADOW_SAMPLES_PER_VOXEL), with its own shadow step. Writes
results.json / results.md under --out.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
from pathlib import Path

import numpy as np

from bench.run import GLBench, errors
from bench.scenes import scene_of
from bench.shadow_scenes import BLOB_CAM, LIGHTS, SHADING, SMOOTH_TF, two_blobs
from server.core.reference import render_reference
from server.render.plan import build_plan
from server.volumes.model import Geometry, Volume

REF_STEP = 0.05  # voxels: second order (split at cell faces), its own error <= 6e-5 here (docs/accuracy.md)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="voxcast-bench-shadow-step", description=__doc__.split("\n\n")[0])
    p.add_argument("--size", type=int, default=32, help="image width and height")
    p.add_argument("--repeats", type=int, default=3, help="timed warm frames per point (median)")
    p.add_argument("--out", type=Path, default=Path("bench-shadow-step"))
    args = p.parse_args(argv)

    vol = Volume("shadowblobs", "two blobs", two_blobs(), Geometry())
    bench = GLBench()
    rows = []

    def frame(sc, shadow_step=None):
        plan = build_plan(sc, vol, bench.settings)
        if shadow_step is not None:
            plan = dataclasses.replace(plan, shadow_step=shadow_step)
        image, _, ms = bench.frames(vol, plan, args.repeats)
        return image.astype(np.float64), statistics.median(ms), plan

    try:
        for name, light in LIGHTS.items():
            kw = dict(width=args.size, height=args.size, camera=BLOB_CAM, transfer_function=SMOOTH_TF,
                      shading=SHADING, format="npy")
            for d in (0.5, None, 0.125):
                plain = scene_of({**kw, "light": {"direction": light}, "sample_distance": d})
                lit = scene_of({**kw, "light": {"direction": light, "shadows": True}, "sample_distance": d})
                r1 = render_reference(vol.data, vol.geometry, lit, step=REF_STEP)
                r0 = render_reference(vol.data, vol.geometry, plain, step=REF_STEP)
                g1, _, plan = frame(lit)
                plain_d = plan.sample_distance if d is None else d
                g0, t0, _ = frame(scene_of({**kw, "light": {"direction": light}, "sample_distance": plain_d}))
                e0 = errors(g0, r0)  # the reference does not depend on the scene's sample distance
                steps = [None] if d is None else [0.25, 0.5, 1.0]
                for s in steps:
                    g1, t1, plan = frame(lit, s)
                    term = errors(g1 - g0, r1 - r0)
                    row = {"light": name, "sample_distance": plan.sample_distance, "default": d is None,
                           "shadow_step": plan.shadow_step, "term_rmse": term["rmse"],
                           "term_max": term["max_abs"], **errors(g1, r1), "plain_rmse": e0["rmse"],
                           "plain_max": e0["max_abs"], "plain_ms": t0, "ms": t1}
                    rows.append(row)
                    print(f"{name:22s} d {plan.sample_distance:.3g}{' (default)' if d is None else ''} "
                          f"s {plan.shadow_step:.3g}: term {term['rmse']:.1e}/{term['max_abs']:.1e} "
                          f"frame {row['rmse']:.1e}/{row['max_abs']:.1e} (no shadows "
                          f"{e0['rmse']:.1e}/{e0['max_abs']:.1e}) {t0:.1f} / {t1:.1f} ms", flush=True)
        device = bench.device
    finally:
        bench.close()
    args.out.mkdir(parents=True, exist_ok=True)
    meta = {"size": args.size, "repeats": args.repeats, "device": device, "ref_step": REF_STEP}
    (args.out / "results.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    lines = [f"{args.size}x{args.size} frames on {device}; median of {args.repeats} warm frames; reference "
             f"step {REF_STEP} voxel", "",
             "| light | sample distance | shadow step | term RMSE, max | frame RMSE, max | no shadows: RMSE, "
             "max | ms (no shadows) | ms |", "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    lines += [f"| {r['light']} | {r['sample_distance']:g}{' (default)' if r['default'] else ''} | "
              f"{r['shadow_step']:g} | {r['term_rmse']:.1e}, {r['term_max']:.1e} | {r['rmse']:.1e}, "
              f"{r['max_abs']:.1e} | {r['plain_rmse']:.1e}, {r['plain_max']:.1e} | {r['plain_ms']:.1f} | "
              f"{r['ms']:.1f} |" for r in rows]
    (args.out / "results.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
