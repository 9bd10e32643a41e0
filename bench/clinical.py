"""voxcast-bench-clinical: what crop, clip planes, gradient opacity and segmentations cost, and their error.

For each scene of the benchmark's volumes (bench/scenes.py: the CT phantom and the Colin27 MRI) with a
v2 feature, the warm frame's cost with the feature against the SAME scene without it (the ratio the issue
bounds by 1.3x), and the featured frame's error against the float64 reference renderer with the same
feature (RMSE and max over RGBA in [0, 1]). Prints a table and writes results.json and results.md.

Cost is the process's CPU time per frame (the GL thread and llvmpipe's rasteriser threads together;
on a shared host it is less disturbed by other processes than wall time), the median of `--repeats`
frames taken INTERLEAVED: base, featured, base, featured, ..., so a change of the machine's load hits
both alike. Wall medians are reported too, and the 1-minute load average before and after. Each base
scene is a v1 scene (none of the v2 fields): its variant is printed, and `plain` says whether it is the
program of a scene without the v2 code (no CLIP, GRADIENT_OPACITY or LABELS define).

    python -m bench.clinical [--size 128] [--repeats 9] [--ref-voxel-fraction 4] [--out bench-clinical]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path

import numpy as np

from bench.run import GLBench, errors, load_bench
from bench.scenes import MRI_PATH, scene_of
from server.core.reference import render_reference
from server.volumes.model import Geometry, Volume


def mri_segmentation(mri: Volume) -> Volume:
    """A label volume for the MRI in its own, coarser geometry (2x the spacing, every other sample):
    1 = bright tissue (> 100) in the patient's right half, 2 = everything above z = 30 mm (a region to
    hide), 0 elsewhere."""
    data = np.asarray(mri.data)[::2, ::2, ::2]
    g = mri.geometry
    geom = Geometry(spacing=tuple(2 * s for s in g.spacing), origin=g.origin, direction=g.direction)
    nz, ny, nx = data.shape
    k, j, i = np.mgrid[0:nz, 0:ny, 0:nx]
    world = geom.index_to_world(np.stack([i, j, k], -1).reshape(-1, 3).astype(float)).reshape(nz, ny, nx, 3)
    lab = np.zeros(data.shape, np.uint8)
    lab[(data > 100) & (world[..., 0] > 0)] = 1
    lab[world[..., 2] > 30] = 2
    return Volume("bench-mri-labels", "mri labels", lab, geom)


def feature_scenes(scenes: dict, volumes: dict) -> list[tuple[str, str, dict, dict]]:
    """(name, volume, base scene body, the fields added)."""
    out = []
    ct = volumes["ct_phantom"]
    nx, ny, nz = ct.dims
    centre = ct.geometry.index_to_world(np.array([nx - 1, ny - 1, nz - 1]) / 2.0).tolist()
    crop = {"crop": {"min": [0, 0, 0], "max": [nx - 1, 0.7 * (ny - 1), nz - 1]}}  # the "headrest" side off
    plane = {"clip_planes": [{"point": centre, "normal": [1, 1, 0.3]}]}
    six = {"clip_planes": [{"point": centre, "normal": n} for n in
                           ([1, 0.1, 0], [-1, 0.2, 0.3], [0.2, 1, 0], [0, -1, 0.1], [0.1, 0, 1],
                            [0, 0.2, -1])]}
    six["clip_planes"] = [{"point": (np.asarray(centre) - 30 * np.asarray(p["normal"])
                                     / np.linalg.norm(p["normal"])).tolist(), "normal": p["normal"]}
                          for p in six["clip_planes"]]
    gop = {"gradient_opacity": [[0, 0], [20, 0.2], [150, 1]]}
    for base, extra, tag in (("ct_composite", crop, "crop"), ("ct_composite", plane, "clip"),
                             ("ct_composite", six, "clip6"), ("ct_composite_shaded", crop, "crop"),
                             ("ct_composite", gop, "gradient_opacity"),
                             ("ct_composite_shaded", gop, "gradient_opacity"),
                             ("ct_iso_bone", plane, "clip")):
        if base in scenes:
            out.append((f"{base}+{tag}", "ct_phantom", scenes[base], extra))
    if "mri_ch2" in volumes:
        shown = {"labels": {"volume_id": "bench-mri-labels", "segments": [
            {"label": 1, "color": [1.0, 0.3, 0.2], "opacity": 0.3}]}}
        masked = {"labels": {"volume_id": "bench-mri-labels", "segments": [
            {"label": 2, "color": [0, 0, 0], "opacity": 0}]}}
        both = {"labels": {"volume_id": "bench-mri-labels", "segments": [
            {"label": 1, "color": [1.0, 0.3, 0.2], "opacity": 0.3},
            {"label": 2, "color": [0, 0, 0], "opacity": 0}]}}
        for base, extra, tag in (("mri_composite", shown, "segment"), ("mri_composite", masked, "mask"),
                                 ("mri_composite", both, "segment+mask"),
                                 ("mri_composite_shaded", shown, "segment"),
                                 ("mri_composite_shaded", both, "segment+mask"),
                                 ("mri_iso_skin", masked, "mask"),
                                 # the same cut by a plane (z <= 30 mm) instead of the mask: what cutting
                                 # the head open costs without labels
                                 ("mri_iso_skin",
                                  {"clip_planes": [{"point": [0, 0, 30], "normal": [0, 0, -1]}]},
                                  "clip-z30")):
            if base in scenes:
                out.append((f"{base}+{tag}", "mri_ch2", scenes[base], extra))
    return out


V2_DEFINES = ("CLIP", "GRADIENT_OPACITY", "LABELS")


def interleaved(bench, vol, plans: dict, repeats: int) -> tuple[dict, dict, dict]:
    """Warm frames of each plan in turn, `repeats` rounds: per key (median CPU ms, median wall ms, image,
    variant defines)."""
    def frame(plan):
        def run(ctx, plan=plan):
            c = time.process_time()
            t = time.perf_counter()
            f = bench.renderer.draw(vol, plan)
            return f, (time.process_time() - c) * 1e3, (time.perf_counter() - t) * 1e3
        return bench.gl.call(run, timeout=600)

    cpu = {k: [] for k in plans}
    wall = {k: [] for k in plans}
    last = {}
    for k, plan in plans.items():  # warm-up: programs, textures, grids
        last[k] = frame(plan)[0]
    for _ in range(repeats):
        for k, plan in plans.items():
            f, c, w = frame(plan)
            cpu[k].append(c)
            wall[k].append(w)
            last[k] = f
    med = statistics.median
    return {k: med(v) for k, v in cpu.items()}, {k: med(v) for k, v in wall.items()}, last


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="voxcast-bench-clinical", description=__doc__.split("\n\n")[0])
    p.add_argument("--size", type=int, default=128, help="image width and height")
    p.add_argument("--ct-size", type=int, default=96)
    p.add_argument("--repeats", type=int, default=9, help="interleaved warm frames per scene (median)")
    p.add_argument("--ref-voxel-fraction", type=float, default=4.0, help="reference step = spacing / this")
    p.add_argument("--no-reference", action="store_true", help="cost only (no error column)")
    p.add_argument("--scenes", default="", help="comma-separated names (default: all)")
    p.add_argument("--mri", type=Path, default=MRI_PATH)
    p.add_argument("--out", type=Path, default=Path("bench-clinical"))
    args = p.parse_args(argv)

    from server.render.binding import plan_variant
    from server.render.plan import build_plan

    _, scenes, volumes = load_bench(args.ct_size, args.mri)
    by_name = {s.name: s.scene for s in scenes}
    labels = mri_segmentation(volumes["mri_ch2"]) if "mri_ch2" in volumes else None
    rows = []
    load_before = os.getloadavg()[0]
    bench = GLBench()
    try:
        for name, vol_name, base, extra in feature_scenes(by_name, volumes):
            if args.scenes and name not in args.scenes.split(","):
                continue
            vol = volumes[vol_name]
            size = {"width": args.size, "height": args.size}
            plain, featured = scene_of({**base, **size}), scene_of({**base, **size, **extra})
            lab = labels if featured.labels is not None else None
            plans = {"base": build_plan(plain, vol, bench.settings),
                     "feature": build_plan(featured, vol, bench.settings, lab)}
            cpu, wall, frames = interleaved(bench, vol, plans, args.repeats)
            row = {"scene": name, "variant": frames["feature"].variant,
                   "base_variant": frames["base"].variant,
                   "base_plain": not any(d in plan_variant(plans["base"]) for d in V2_DEFINES),
                   "base_cpu_ms": cpu["base"], "feature_cpu_ms": cpu["feature"],
                   "ratio": cpu["feature"] / cpu["base"],
                   "base_ms": wall["base"], "feature_ms": wall["feature"],
                   "wall_ratio": wall["feature"] / wall["base"]}
            if not args.no_reference:
                t = time.perf_counter()
                step = min(vol.geometry.spacing) / args.ref_voxel_fraction
                ref = render_reference(vol.data, vol.geometry, featured, step=step,
                                       labels=(lab.data, lab.geometry) if lab is not None else None)
                row.update(errors(frames["feature"].image.astype(np.float64), ref),
                           reference_s=time.perf_counter() - t)
            rows.append(row)
            err = f"rmse {row['rmse']:.2e}  max {row['max_abs']:.2e}" if "rmse" in row else ""
            print(f"{name:40s} cpu {row['base_cpu_ms']:8.1f} -> {row['feature_cpu_ms']:8.1f} ms"
                  f"  x{row['ratio']:.2f}  (wall x{row['wall_ratio']:.2f})  {err}  ({row['variant']})",
                  flush=True)
        device = bench.device
    finally:
        bench.close()
    load_after = os.getloadavg()[0]
    args.out.mkdir(parents=True, exist_ok=True)
    meta = {"size": args.size, "ct_size": args.ct_size, "repeats": args.repeats, "device": device,
            "ref_voxel_fraction": args.ref_voxel_fraction, "load_before": load_before,
            "load_after": load_after, "cpus": os.cpu_count()}
    (args.out / "results.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    head = (f"{args.size}x{args.size} frames on {device}; CPU ms per frame, median of {args.repeats} "
            f"interleaved warm frames; load average {load_before:.1f} before, {load_after:.1f} after "
            f"({os.cpu_count()} CPUs); error against the reference at spacing / {args.ref_voxel_fraction:g}")
    lines = [head, "",
             "| scene | without (CPU) | with (CPU) | ratio | wall ratio | RMSE | max abs | base: v1 prog. |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | --- |"]
    for r in rows:
        err = f"{r['rmse']:.1e} | {r['max_abs']:.1e}" if "rmse" in r else "- | -"
        lines.append(f"| {r['scene']} | {r['base_cpu_ms']:.1f} ms | {r['feature_cpu_ms']:.1f} ms | "
                     f"{r['ratio']:.2f} | {r['wall_ratio']:.2f} | {err} | "
                     f"{'yes' if r['base_plain'] else 'NO'} |")
    (args.out / "results.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
