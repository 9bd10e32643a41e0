"""`voxcast-bench`: sweep quality settings, time the GL renderer warm, measure its error against the
converged reference, print a table, write results.json and speed_vs_error.png with the DEFAULT marked.

Settings swept per scene: sample_distance (fractions of the smallest spacing, `DISTANCES_VOXELS`), and for
composite scenes pre-integration on/off x jitter on/off; samples_per_pixel 4 at two distances with the
service's defaults. The default point (`default` in the JSON, a star in the plot) is the one a scene
with `sample_distance`, `preintegration` and `jitter` all null gets: d = min(spacing) /
DEFAULT_SAMPLES_PER_VOXEL, pre-integration as plan.use_preintegration chooses it for the scene's TF
(`default_preintegration` in the JSON) and DEFAULT_JITTER, all in server/render/plan.py.

Timing: each point renders once to warm up (texture upload, TF tables, the TF's pieces), then
`--repeats` frames; the time is the median of the renderer's own frame times (draw + read-back of the
float framebuffer, on the GL thread; the plan, TF tables and pieces included, is made before and its
time is reported separately in the JSON as `plan_ms`).
Error: the GL's float32 (H, W, 4) frame against server.core.reference.render_reference of the same scene
(same sub-pixel pattern) at step = min(spacing) / `--ref-voxel-fraction`; RMSE and max abs over RGBA.
The reference's own error is estimated once per scene as |ref(step) - ref(2 step)| (second order: the
error of ref(step) is about a third of that). The linear field's scenes (spike TFs) have their exact frame
instead (server/core/reference_linear.py).
Error estimate: on every spp-1 row with the service's own choices at that step (composite: the default
pre-integration and jitter), the frame's `estimate_error` estimate (its companion frame drawn as the
service does, server/render/estimate.py) beside the true error: `estimate_rmse`, `estimate_max`.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from bench.scenes import MRI_PATH, BenchVolume, bench_scenes, ct_phantom, linear_u16, mri_head, scene_of
from server.core.error_estimate import estimate
from server.core.reference import render_reference
from server.core.reference_linear import render_linear
from server.core.scene import Scene
from server.render.plan import use_preintegration

DISTANCES_VOXELS = (2.0, 1.0, 0.5, 0.25, 0.125)  # sample_distance as fractions of the smallest spacing
SPP = (1, 4)


def parse(argv):
    p = argparse.ArgumentParser(prog="voxcast-bench", description=__doc__.split("\n\n")[0])
    p.add_argument("--full", action="store_true", help="512x512 images and the full sweep (slow)")
    p.add_argument("--size", type=int, default=None,
                   help="image width = height (default 48; 512 with --full)")
    p.add_argument("--repeats", type=int, default=5, help="timed frames per point (median)")
    p.add_argument("--ref-voxel-fraction", type=float, default=8.0, help="reference step = spacing / this")
    p.add_argument("--distances", default="",
                   help="comma-separated sample distances in voxels (default 2,1,0.5,0.25; --full adds "
                        "0.125)")
    p.add_argument("--scenes", default="", help="comma-separated scene names (default: all)")
    p.add_argument("--out", type=Path, default=Path("bench-results"),
                   help="folder for results.json and the plot")
    p.add_argument("--mri", type=Path, default=MRI_PATH,
                   help="the MRI (default: the embedded Colin27 head; MRI scenes skipped if absent)")
    p.add_argument("--no-plot", action="store_true")
    p.add_argument("--replot", type=Path, default=None,
                   help="only redraw the plot (and the default marks) from an earlier results.json")
    p.add_argument("--peer", default="", metavar="cpu,gpu",
                   help="compare with VTK's CPU and/or GPU volume mapper at equal error instead (the `peer` "
                        "extra: pip install vtk); writes peer.json (bench/peer.py)")
    p.add_argument("--fps", action="store_true",
                   help="warm frames per second of every scene, still and interactive, at --size (default "
                        "1024) with the CT phantom at --ct-size (the GPU-host check; bench/fps.py)")
    p.add_argument("--march", default="fragment", metavar="fragment,compute",
                   help="--fps: the ray march's shader stages to time, comma-separated, interleaved in one "
                        "run (VOXCAST_MARCH; default fragment)")
    p.add_argument("--ct-depth", type=int, default=None,
                   help="--fps: the CT phantom's depth in slices (default 0.75 x --ct-size; 512 with "
                        "--ct-size 512 makes a 512^3 volume)")
    p.add_argument("--ct-size", type=int, default=None,
                   help="--peer / --fps: the CT phantom's width (n x n x 0.75 n voxels; default 256 for "
                        "--peer, 512 for --fps)")
    p.add_argument("--peer-distances", default="2,1,0.5,0.25",
                   help="--peer: sample distances in voxels (smallest spacing), every renderer")
    p.add_argument("--sizes", default="",
                   help="--peer: comma-separated frame sizes, one run (default 192,512; --size gives one)")
    p.add_argument("--rounds", type=int, default=3,
                   help="--peer: rounds, the peers interleaved in each; a point's time is the median of its "
                        "rounds' medians of --repeats warm frames")
    p.add_argument("--compute", action="store_true",
                   help="--peer: also the compute-shader march (VOXCAST_MARCH=compute), still frames, as "
                        "extra rows (a second service)")
    p.add_argument("--previous", type=Path, default=None,
                   help="--peer: an earlier peer.json to compare voxcast's times with (default "
                        "docs/performance-peer.json)")
    return p.parse_args(argv)


def load_bench(ct_size: int, mri: Path, names: str = "", spikes: bool = False, ct_depth: int | None = None):
    """The benchmark's volumes and scenes: the CT phantom of width ct_size (and ct_depth slices, default
    0.75 ct_size), the MRI when `mri` exists, with
    `spikes` the linear uint16 field of the spike TF, and the scenes on them (only the comma-separated
    `names`, when given). Returns (BenchVolume by name, the scenes, the service's Volume by name)."""
    from server.volumes.model import Volume

    vols: dict[str, BenchVolume] = {"ct_phantom": ct_phantom(ct_size, ct_depth)}
    if spikes:
        vols["linear_u16"] = linear_u16()
    if mri.exists():
        vols["mri_ch2"] = mri_head(mri)
    scenes = [s for s in bench_scenes({**vols, "mri_ch2": vols.get("mri_ch2", vols["ct_phantom"])})
              if s.volume in vols]
    if names:
        want = set(names.split(","))
        scenes = [s for s in scenes if s.name in want]
    volumes = {k: Volume(f"bench-{k}", k, v.data, v.geometry) for k, v in vols.items()}
    return vols, scenes, volumes


class GLBench:
    """The GL renderer on its own thread, as the service runs it: one renderer per march (shader stage,
    VOXCAST_MARCH) on the same context, each compiling its programs at start-up; `renderer` is the first."""

    def __init__(self, marches: tuple[str, ...] = ("fragment",)):
        import tempfile

        from server.config import Settings
        from server.render.gl_thread import GLThread
        from server.render.programs import gl_version_for
        from server.render.renderer import Renderer

        self.settings = Settings(data_dir=Path(tempfile.mkdtemp(prefix="voxcast-bench-")), demo_volume=False)
        self.gl = GLThread(queue_size=4, device_index=self.settings.gl_device,
                           require=max(gl_version_for(m) for m in marches))
        self.gl.start()
        self.renderers = {m: self.gl.call(lambda ctx, m=m: Renderer(ctx, self.settings.model_copy(
            update={"march": m})), timeout=300) for m in marches}
        self.renderer = self.renderers[marches[0]]
        self.device = self.gl.call(lambda ctx: ctx.info.get("GL_RENDERER", "?"))

    def interleaved(self, volume, plan, marches,
                    repeats: int) -> dict[str, tuple[float, list[float], list[float]]]:
        """Per march: (the first frame's ms, the `repeats` warm frames' ms, their process CPU ms), the
        marches' frames taken in turn (A B A B ...) after each one's first frame."""
        def frame(m: str) -> tuple[float, float]:
            r, c = self.renderers[m], time.process_time()
            _, ms = self.gl.call(lambda ctx: r.render(volume, plan), timeout=600)
            return ms, (time.process_time() - c) * 1e3

        first = {m: frame(m)[0] for m in marches}
        warm: dict[str, list[tuple[float, float]]] = {m: [] for m in marches}
        for _ in range(repeats):
            for m in marches:
                warm[m].append(frame(m))
        return {m: (first[m], [w for w, _ in warm[m]], [c for _, c in warm[m]]) for m in marches}

    def cpu_interleaved(self, draws, repeats: int) -> tuple[list[np.ndarray], list[list[float]]]:
        """`draws`: (renderer, volume, plan) each. Each is drawn once (the warm-up, which compiles), then
        `repeats` rounds in turn (A B A B ...) so that all see the same load. Returns each one's last frame
        and the process CPU ms of its warm frames (llvmpipe's threads included)."""
        def frame(renderer, volume, plan) -> tuple[np.ndarray, float]:
            c = time.process_time()
            image = self.gl.call(lambda ctx: renderer.draw(volume, plan), timeout=600).image
            return image, (time.process_time() - c) * 1e3

        images = [frame(*d)[0] for d in draws]
        cpu: list[list[float]] = [[] for _ in draws]
        for _ in range(repeats):
            for i, d in enumerate(draws):
                images[i], ms = frame(*d)
                cpu[i].append(ms)
        return images, cpu

    def render(self, volume, scene: Scene, repeats: int) -> tuple[np.ndarray, list[float], float]:
        from server.render.plan import build_plan

        t = time.perf_counter()
        plan = build_plan(scene, volume, self.settings)
        plan_ms = (time.perf_counter() - t) * 1e3
        image, _, times = self.frames(volume, plan, repeats)
        return image.astype(np.float64), times, plan_ms

    def frames(self, volume, plan, repeats: int) -> tuple[np.ndarray, float, list[float]]:
        """(the last frame, the first frame's ms: the warm-up, the `repeats` warm frames' ms)."""
        image, first = self.gl.call(lambda ctx: self.renderer.render(volume, plan), timeout=600)
        times = []
        for _ in range(repeats):
            image, ms = self.gl.call(lambda ctx: self.renderer.render(volume, plan), timeout=600)
            times.append(ms)
        return image, first, times

    def error_estimate(self, volume, scene: Scene, image: np.ndarray) -> dict:
        """The service's estimate of this frame's error (`estimate_error`), as the API computes it."""
        from server.render.estimate import companion_plan, plan_error_model
        from server.render.plan import build_plan

        plan = build_plan(scene, volume, self.settings)
        other_plan, ratio = companion_plan(scene, volume, self.settings, plan)
        other, ms = self.gl.call(lambda ctx: self.renderer.render(volume, other_plan), timeout=600)
        got = estimate(image, other, ratio, plan_error_model(plan))
        return {"estimate_rmse": got.rmse, "estimate_max": got.max, "estimate_ratio": ratio,
                "estimate_ms": ms}

    def close(self):
        for r in self.renderers.values():
            self.gl.call(lambda ctx, r=r: r.release())
        self.gl.stop()


def errors(img: np.ndarray, ref: np.ndarray) -> dict:
    d = img - ref
    return {"rmse": float(np.sqrt(np.mean(d**2))), "max_abs": float(np.max(np.abs(d)))}


def settings_for(mode: str, distances, spp: int, auto_pre: bool) -> list[dict]:
    """The sweep of one scene at one spp: dicts of sample_distance_voxels, preintegration, jitter.
    auto_pre: what `"preintegration": null` chooses for this scene (plan.use_preintegration)."""
    from server.render.plan import DEFAULT_JITTER

    composite = mode == "composite"
    if spp != 1:  # the service's defaults, at two distances
        ds = [d for d in distances if d in (1.0, 0.5)] or list(distances[:2])
        return [{"sample_distance_voxels": d, "preintegration": auto_pre if composite else None,
                 "jitter": DEFAULT_JITTER if composite else None} for d in ds]
    if not composite:
        return [{"sample_distance_voxels": d, "preintegration": None, "jitter": None} for d in distances]
    return [{"sample_distance_voxels": d, "preintegration": pre, "jitter": jit}
            for pre in (False, True) for jit in (False, True) for d in distances]


def is_default(row: dict) -> bool:
    """The setting a scene with sample_distance, preintegration and jitter all null gets."""
    from server.render.plan import DEFAULT_JITTER, DEFAULT_SAMPLES_PER_VOXEL

    same = abs(row["sample_distance_voxels"] - 1.0 / DEFAULT_SAMPLES_PER_VOXEL) < 1e-9 and row["spp"] == 1
    if row["mode"] == "composite":
        auto = row.get("default_preintegration")
        same = same and row["preintegration"] == auto and row["jitter"] == DEFAULT_JITTER
    return same


def service_choice(row: dict) -> bool:
    """Whether the row's integrator and jitter are what the service picks for the scene at that step."""
    from server.render.plan import DEFAULT_JITTER

    if row["mode"] != "composite":
        return True
    return row["preintegration"] == row["default_preintegration"] and row["jitter"] == DEFAULT_JITTER


def main(argv: list[str] | None = None) -> int:
    args = parse(sys.argv[1:] if argv is None else argv)
    if args.fps:
        from bench.fps import run_fps

        args.ct_size = args.ct_size or 512
        return run_fps(args)
    if args.peer:
        from bench.peer_run import PREVIOUS, run_peer

        args.ct_size = args.ct_size or 256
        args.previous = args.previous or PREVIOUS
        if args.size and not args.sizes:
            args.sizes = str(args.size)
        return run_peer(args)
    from bench.plot import markdown_table

    if args.replot is not None:
        from bench.plot import plot

        saved = json.loads(args.replot.read_text())
        for row in saved["rows"]:
            row["default"] = is_default(row)
        args.out.mkdir(parents=True, exist_ok=True)
        plot(saved["rows"], args.out / "speed_vs_error.png", saved["meta"])
        (args.out / "results.md").write_text(markdown_table(saved["rows"]))
        print(f"wrote {args.out / 'speed_vs_error.png'} and {args.out / 'results.md'}")
        return 0
    size = args.size or (512 if args.full else 48)
    bench_vols, scenes, volumes = load_bench(192 if args.full else 96, args.mri, args.scenes, spikes=True)
    if args.distances:
        distances = tuple(float(d) for d in args.distances.split(","))
    else:
        distances = DISTANCES_VOXELS if args.full else DISTANCES_VOXELS[:4]

    gl = GLBench()
    rows = []
    print(f"GL device: {gl.device}; image {size}x{size}; "
          f"reference step = spacing/{args.ref_voxel_fraction:g}")
    print(f"{'scene':22} {'d/vox':>6} {'pre':>4} {'jit':>4} {'spp':>4} {'ms (median)':>12} {'RMSE':>10} "
          f"{'max abs':>10}")
    try:
        for bs in scenes:
            vol = volumes[bs.volume]
            h = min(vol.geometry.spacing)
            ref_step = h / args.ref_voxel_fraction
            for spp in SPP:
                base = {**bs.scene, "width": size, "height": size, "samples_per_pixel": spp, "format": "npy"}
                t = time.perf_counter()
                linear = bench_vols[bs.volume].linear
                if linear is not None:  # exact
                    ref = render_linear(*linear, vol.dims, vol.geometry, scene_of(base))
                else:
                    ref = render_reference(vol.data, vol.geometry, scene_of(base), step=ref_step)
                ref_seconds = time.perf_counter() - t
                ref_self = None
                if spp == 1 and linear is None:
                    coarse = render_reference(vol.data, vol.geometry, scene_of(base),
                                              step=2 * ref_step)
                    ref_self = errors(coarse, ref)
                mode = base.get("mode", "composite")
                auto_pre = use_preintegration(scene_of(base), vol)
                for st in settings_for(mode, distances, spp, auto_pre):
                    dv = st["sample_distance_voxels"]
                    scene = scene_of({**base, "sample_distance": dv * h,
                                                  "preintegration": st["preintegration"],
                                                  "jitter": st["jitter"]})
                    img, times, plan_ms = gl.render(vol, scene, args.repeats)
                    row = {"scene": bs.name, "volume": bs.volume, "mode": scene.mode, "width": size,
                           "height": size, "sample_distance": dv * h, **st, "spp": spp,
                           "ms_median": statistics.median(times), "ms_all": times, "plan_ms": plan_ms,
                           **errors(img, ref), "reference_step": ref_step, "reference_seconds": ref_seconds,
                           "reference_self_error": ref_self, "default_preintegration": auto_pre}
                    row["default"] = is_default(row)
                    if spp == 1 and service_choice(row):
                        row.update(gl.error_estimate(vol, scene, img))
                    rows.append(row)
                    flag = lambda v: "-" if v is None else ("on" if v else "off")  # noqa: E731
                    print(f"{bs.name:22} {dv:6.3g} {flag(st['preintegration']):>4} {flag(st['jitter']):>4} "
                          f"{spp:4d} {row['ms_median']:12.1f} {row['rmse']:10.2e} {row['max_abs']:10.2e}"
                          f"{'  <- default' if row['default'] else ''}", flush=True)
    finally:
        gl.close()
    args.out.mkdir(parents=True, exist_ok=True)
    meta = {"device": gl.device, "size": size, "repeats": args.repeats,
            "ref_voxel_fraction": args.ref_voxel_fraction}
    (args.out / "results.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    (args.out / "results.md").write_text(markdown_table(rows))
    if not args.no_plot:
        from bench.plot import plot

        plot(rows, args.out / "speed_vs_error.png", meta)
    plot_note = "" if args.no_plot else f" and {args.out / 'speed_vs_error.png'}"
    print(f"wrote {args.out / 'results.json'}{plot_note}")
    return 0
