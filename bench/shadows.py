"""Shadows' cost and error (issue 19): each bench scene with the headlight, with a directional light
without shadows, and with shadows at a sweep of sample distances (the service's shadow step rule), timed
on the GL renderer and compared with the float64 reference.

    python -m bench.shadows [--size 64] [--ct-size 48] [--scenes ct_composite_shaded,...] [--plot PNG]

Prints a table and writes results.json / results.md under --out (and the speed-vs-error plot with
--plot). Times are medians of warm frames (wall) and the process's CPU time per frame (llvmpipe's
threads run in this process, so that is the CPU the frame cost, less sensitive to other load). The light
is oblique (from the upper front left); "light" is the same light with shadows off; "volume" is the
default shadowed frame with `shadow_method: "volume"` (the light-transmittance volume: its build, once,
in its own column; the frame times are warm, with the volume cached).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import time
from pathlib import Path

import numpy as np

from bench.run import GLBench, errors, load_bench
from bench.scenes import MRI_PATH, scene_of
from server.core.reference import render_reference
from server.render.plan import covered_pixels, domain_diagonal, shadow_samples_of

LIGHT = [0.5, 0.4, -1.0]  # travels down and towards +x, +y
SCENES = ("ct_composite_shaded", "ct_iso_bone", "mri_composite_shaded", "mri_iso_skin")
SWEEP = (1.0, 0.5, 0.25, 0.125)  # shadowed sample distances, voxels of the smallest spacing


def timed(bench: GLBench, vol, plan, repeats: int) -> tuple[np.ndarray, float, float]:
    """(frame, median warm wall ms, CPU ms per warm frame)."""
    bench.frames(vol, plan, 0)  # warm: programs, textures, grids
    cpu = time.process_time()
    image, _, ms = bench.frames(vol, plan, repeats)
    cpu_ms = (time.process_time() - cpu) * 1e3 / (repeats + 1)  # frames() renders a warm-up frame too
    return image.astype(np.float64), statistics.median(ms), cpu_ms


def shadow_count(sc, vol, plan) -> int:
    """The shadow samples this frame counts against max_shadow_samples_per_frame (0 without shadows)."""
    if plan.shadow_step is None:
        return 0
    if plan.light_volume is not None:  # its build: a shadow march per texel
        per = min(math.ceil(domain_diagonal(vol) / plan.shadow_step) + 1, plan.light_volume.max_samples)
        return plan.light_volume.texels * per
    rays, per = shadow_samples_of(sc, vol, plan.max_samples_per_ray, plan.shadow_step)
    return covered_pixels(sc, vol) * sc.samples_per_pixel * rays * per


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="voxcast-bench-shadows", description=__doc__.split("\n\n")[0])
    p.add_argument("--size", type=int, default=64, help="image width and height")
    p.add_argument("--ct-size", type=int, default=48)
    p.add_argument("--repeats", type=int, default=5, help="timed warm frames per point (median)")
    p.add_argument("--ref-voxel-fraction", type=float, default=8.0, help="reference step = spacing / this")
    p.add_argument("--scenes", default=",".join(SCENES[:2]), help="comma-separated bench scene names")
    p.add_argument("--no-sweep", action="store_true", help="only headlight, light and default shadows")
    p.add_argument("--mri", type=Path, default=MRI_PATH)
    p.add_argument("--out", type=Path, default=Path("bench-shadows"))
    p.add_argument("--plot", type=Path, default=None, help="write the speed-vs-error plot here")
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
            body = {**by_name[name].scene, "width": args.size, "height": args.size, "format": "npy"}
            voxel = min(vol.geometry.spacing)
            step = voxel / args.ref_voxel_fraction
            configs = [("headlight", {}, None), ("light", {"light": {"direction": LIGHT}}, None),
                       ("shadows", {"light": {"direction": LIGHT, "shadows": True}}, None),
                       ("volume", {"light": {"direction": LIGHT, "shadows": True}, "shadow_method": "volume"},
                        None)]
            if not args.no_sweep:
                configs += [("shadows", {"light": {"direction": LIGHT, "shadows": True}}, d) for d in SWEEP]
            refs: dict[str, np.ndarray] = {}
            for key, extra, d in configs:
                sc = scene_of({**body, **extra, "sample_distance": None if d is None else d * voxel})
                plan = build_plan(sc, vol, bench.settings)
                builds = bench.renderer.light_volumes.builds
                image, ms, cpu_ms = timed(bench, vol, plan, args.repeats)
                built = bench.renderer.light_volumes.builds > builds  # in timed()'s first (warm-up) frame
                build_ms = bench.renderer.light_volumes.last_build_ms if built else None
                t = time.perf_counter()
                ref_key = "shadows" if key == "volume" else key  # the same exact frame
                if ref_key not in refs:  # the reference does not depend on the scene's sample distance
                    refs[ref_key] = render_reference(vol.data, vol.geometry, sc, step=step)
                variant = bench.gl.call(lambda ctx, plan=plan: bench.renderer.draw(vol, plan).variant)
                row = {"scene": name, "config": key, "default": d is None, "variant": variant,
                       "sample_distance_voxels": plan.sample_distance / voxel,
                       "shadow_step_voxels": None if plan.shadow_step is None else plan.shadow_step / voxel,
                       "ms_median": ms, "cpu_ms": cpu_ms, **errors(image, refs[ref_key]),
                       "light_volume_build_ms": build_ms,
                       "light_volume_texels": None if plan.light_volume is None else plan.light_volume.texels,
                       "shadow_samples": shadow_count(sc, vol, plan),
                       "reference_s": time.perf_counter() - t}
                rows.append(row)
                print(f"{name:22s} {key:9s} d {row['sample_distance_voxels']:.3g}{' (default)' * (d is None)}"
                      f" {ms:8.1f} ms {cpu_ms:8.1f} cpu ms  rmse {row['rmse']:.2e} max {row['max_abs']:.2e}"
                      f"  {variant}" + (f"  light volume built in {build_ms:.0f} ms" if built else ""),
                      flush=True)
        device = bench.device
    finally:
        bench.close()
    args.out.mkdir(parents=True, exist_ok=True)
    meta = {"size": args.size, "ct_size": args.ct_size, "repeats": args.repeats, "device": device,
            "light": LIGHT, "ref_voxel_fraction": args.ref_voxel_fraction,
            "load_average": list(os.getloadavg())}
    (args.out / "results.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    lines = [f"{args.size}x{args.size} frames on {device}; median of {args.repeats} warm frames; light "
             f"{LIGHT}; error against the reference at spacing / {args.ref_voxel_fraction:g}; load average "
             f"{meta['load_average'][0]:.1f}", "",
             "| scene | config | d (voxels) | shadow step | ms (median) | CPU ms / frame | RMSE | max "
             "| shadow samples (counted) | light volume build ms (texels) |",
             "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for r in rows:
        s = "-" if r["shadow_step_voxels"] is None else f"{r['shadow_step_voxels']:g}"
        cells = [r["scene"], r["config"], f"{r['sample_distance_voxels']:g}", s, f"{r['ms_median']:.1f}",
                 f"{r['cpu_ms']:.1f}", f"{r['rmse']:.1e}", f"{r['max_abs']:.1e}",
                 f"{r['shadow_samples']:.2g}",
                 "-" if r["light_volume_build_ms"] is None else
                 f"{r['light_volume_build_ms']:.0f} ({r['light_volume_texels']:.2g})"]
        if r["default"]:
            cells = [f"**{c}**" for c in cells]
        lines.append("| " + " | ".join(cells) + " |")
    (args.out / "results.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    if args.plot is not None:
        plot(rows, args.plot, meta)
    return 0


def plot(rows: list[dict], path: Path, meta: dict) -> None:
    """One panel per scene: CPU ms per frame against RMSE (log-log); the shadows' sample-distance sweep
    as a line, its default as a star, the light volume's warm frame, the light without shadows and the
    headlight as markers."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(dict.fromkeys(r["scene"] for r in rows))
    fig, axes = plt.subplots(1, len(names), figsize=(5.0 * len(names), 4.2), dpi=100, squeeze=False)
    for ax, name in zip(axes.flat, names):
        mine = [r for r in rows if r["scene"] == name]
        sweep = sorted(((r["sample_distance_voxels"], r["cpu_ms"], max(r["rmse"], 1e-9)) for r in mine
                        if r["config"] == "shadows" and not r["default"]), reverse=True)
        if sweep:
            ds, xs, ys = zip(*sweep)
            ax.plot(xs, ys, "o-", color="tab:blue", label="shadows (sample distance sweep)", markersize=4)
            for d, x, y in sweep:
                ax.annotate(f"{d:g}", (x, y), textcoords="offset points", xytext=(3, 3), fontsize=6)
        marks = {"headlight": ("s", "tab:gray"), "light": ("^", "tab:green"), "shadows": ("*", "gold"),
                 "volume": ("D", "tab:red")}  # shadow_method "volume": warm frames (its build apart)
        for r in mine:
            if not r["default"]:
                continue
            m, c = marks[r["config"]]
            ax.plot([r["cpu_ms"]], [max(r["rmse"], 1e-9)], marker=m, color=c,
                    markersize=15 if m == "*" else 8,
                    markeredgecolor="black", linestyle="none",
                    label=f"{r['config']} (default, d {r['sample_distance_voxels']:g})")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_title(name, fontsize=10)
        ax.set_xlabel("CPU ms per frame (llvmpipe)", fontsize=8)
        ax.set_ylabel("RMSE vs reference", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f"voxcast shadows: speed vs error - {meta['device']}, {meta['size']}x{meta['size']} px, "
                 f"light {meta['light']}; labels: sample distance in voxels", fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 0.94))
    fig.savefig(path)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())
