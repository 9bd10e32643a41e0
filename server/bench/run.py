"""`voxcast bench`: sweep sample_distance (and samples_per_pixel), time the GL renderer warm, measure its
error against the converged reference, print a table, write results.json and speed_vs_error.png.

Timing: each point renders once to warm up (texture upload, TF table), then `--repeats` frames; the time is
the median of the renderer's own frame times (draw + read-back of the float framebuffer, on the GL thread).
Error: the GL's float32 (H, W, 4) frame against server.core.reference.render_reference of the same scene
(same sub-pixel pattern) at step = min(spacing) / `--ref-voxel-fraction`; RMSE and max abs over RGBA.
The reference's own error is estimated once per scene as |ref(step) - ref(2 step)| (second order: the
error of ref(step) is about a third of that).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from server.api.schemas import Scene
from server.bench.scenes import MRI_PATH, BenchVolume, bench_scenes, ct_phantom, mri_head
from server.core.reference import render_reference

DISTANCES_VOXELS = (2.0, 1.0, 0.5, 0.25, 0.125)  # sample_distance as fractions of the smallest spacing
SPP = (1, 4)


def parse(argv):
    p = argparse.ArgumentParser(prog="voxcast bench", description=__doc__.split("\n\n")[0])
    p.add_argument("--full", action="store_true", help="512x512 images and the full sweep (slow)")
    p.add_argument("--size", type=int, default=None,
                   help="image width = height (default 48; 512 with --full)")
    p.add_argument("--repeats", type=int, default=5, help="timed frames per point (median)")
    p.add_argument("--ref-voxel-fraction", type=float, default=8.0, help="reference step = spacing / this")
    p.add_argument("--scenes", default="", help="comma-separated scene names (default: all)")
    p.add_argument("--out", type=Path, default=Path("bench-results"),
                   help="folder for results.json and the plot")
    p.add_argument("--mri", type=Path, default=MRI_PATH,
                   help="the Colin27 ch2.nii.gz (MRI scenes skipped if absent)")
    p.add_argument("--no-plot", action="store_true")
    return p.parse_args(argv)


class GLBench:
    """The GL renderer on its own thread, as the service runs it."""

    def __init__(self):
        import tempfile

        from server.config import Settings
        from server.render.gl_thread import GLThread
        from server.render.renderer import Renderer

        self.settings = Settings(data_dir=Path(tempfile.mkdtemp(prefix="voxcast-bench-")), demo_volume=False)
        self.gl = GLThread(queue_size=4, device_index=self.settings.gl_device)
        self.gl.start()
        self.renderer = self.gl.call(lambda ctx: Renderer(ctx, self.settings), timeout=300)
        self.device = self.gl.call(lambda ctx: ctx.info.get("GL_RENDERER", "?"))

    def render(self, volume, scene: Scene, repeats: int) -> tuple[np.ndarray, list[float]]:
        from server.render.plan import build_plan

        plan = build_plan(scene, volume, self.settings)
        image, _ = self.gl.call(lambda ctx: self.renderer.render(volume, plan), timeout=600)  # warm-up
        times = []
        for _ in range(repeats):
            image, ms = self.gl.call(lambda ctx: self.renderer.render(volume, plan), timeout=600)
            times.append(ms)
        return image.astype(np.float64), times

    def close(self):
        self.gl.call(lambda ctx: self.renderer.release())
        self.gl.stop()


def errors(img: np.ndarray, ref: np.ndarray) -> dict:
    d = img - ref
    return {"rmse": float(np.sqrt(np.mean(d**2))), "max_abs": float(np.max(np.abs(d)))}


def main(argv: list[str] | None = None) -> int:
    args = parse(sys.argv[1:] if argv is None else argv)
    size = args.size or (512 if args.full else 48)
    from server.volumes.model import Volume

    vols: dict[str, BenchVolume] = {"ct_phantom": ct_phantom(192 if args.full else 96)}
    if args.mri.exists():
        import server.bench.scenes as sc_mod

        sc_mod.MRI_PATH = args.mri
        vols["mri_ch2"] = mri_head()
    scenes = [s for s in bench_scenes({**vols, "mri_ch2": vols.get("mri_ch2", vols["ct_phantom"])})
              if s.volume in vols]
    if args.scenes:
        want = set(args.scenes.split(","))
        scenes = [s for s in scenes if s.name in want]
    volumes = {k: Volume(f"bench-{k}", k, v.data, v.geometry) for k, v in vols.items()}
    distances = DISTANCES_VOXELS if args.full else DISTANCES_VOXELS[:4]
    spps = SPP

    gl = GLBench()
    rows = []
    print(f"GL device: {gl.device}; image {size}x{size}; "
          f"reference step = spacing/{args.ref_voxel_fraction:g}")
    print(f"{'scene':22} {'d/vox':>6} {'spp':>4} {'ms (median)':>12} {'RMSE':>10} {'max abs':>10}")
    try:
        for bs in scenes:
            vol = volumes[bs.volume]
            h = min(vol.geometry.spacing)
            ref_step = h / args.ref_voxel_fraction
            for spp in spps:
                base = {**bs.scene, "width": size, "height": size, "samples_per_pixel": spp, "format": "npy"}
                t = time.perf_counter()
                ref = render_reference(vol.data, vol.geometry, Scene.model_validate(base), step=ref_step)
                ref_seconds = time.perf_counter() - t
                ref_self = None
                if spp == 1:
                    coarse = render_reference(vol.data, vol.geometry, Scene.model_validate(base),
                                              step=2 * ref_step)
                    ref_self = errors(coarse, ref)
                for dv in distances if spp == 1 else distances[1:3]:
                    scene = Scene.model_validate({**base, "sample_distance": dv * h})
                    img, times = gl.render(vol, scene, args.repeats)
                    row = {"scene": bs.name, "volume": bs.volume, "mode": scene.mode, "width": size,
                           "height": size, "sample_distance": dv * h, "sample_distance_voxels": dv,
                           "spp": spp,
                           "ms_median": statistics.median(times), "ms_all": times, **errors(img, ref),
                           "reference_step": ref_step, "reference_seconds": ref_seconds,
                           "reference_self_error": ref_self}
                    rows.append(row)
                    print(f"{bs.name:22} {dv:6.3g} {spp:4d} {row['ms_median']:12.1f} {row['rmse']:10.2e} "
                          f"{row['max_abs']:10.2e}", flush=True)
    finally:
        gl.close()
    args.out.mkdir(parents=True, exist_ok=True)
    meta = {"device": gl.device, "size": size, "repeats": args.repeats,
            "ref_voxel_fraction": args.ref_voxel_fraction}
    (args.out / "results.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    if not args.no_plot:
        plot(rows, args.out / "speed_vs_error.png", meta)
    plot_note = "" if args.no_plot else f" and {args.out / 'speed_vs_error.png'}"
    print(f"wrote {args.out / 'results.json'}{plot_note}")
    return 0


def plot(rows: list[dict], path: Path, meta: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 5.5), dpi=110)
    scene_names = sorted({r["scene"] for r in rows})
    colours = {n: plt.cm.tab10(i % 10) for i, n in enumerate(scene_names)}
    for name, spp in sorted({(r["scene"], r["spp"]) for r in rows}):
        # joined in order of sample distance (coarse to fine), not of the (noisy) time
        pts = sorted(((r["sample_distance_voxels"], r["ms_median"], max(r["rmse"], 1e-9)) for r in rows
                      if r["scene"] == name and r["spp"] == spp), reverse=True)
        ds, xs, ys = zip(*pts)
        ax.plot(xs, ys, "o-" if spp == 1 else "s--", color=colours[name], label=f"{name} (spp {spp})")
        for d, x, y in pts:
            ax.annotate(f"{d:g}", (x, y), textcoords="offset points", xytext=(3, 3), fontsize=7,
                        color=colours[name])
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("warm GL frame time, median (ms)")
    ax.set_ylabel("RMSE vs converged reference (float RGBA)")
    ax.set_title(f"voxcast speed vs error — {meta['device']}, {meta['size']}x{meta['size']}\n"
                 "labels: sample_distance in voxels (smallest spacing)", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
