"""CPU time and samples per second of the render at the steps that reach VTK GPU's error, optionally A/B
against another shader tree: `python -m bench.inner_loop [--sizes 192,512] [--against DIR]`.

Issue 20 (lever 4, the inner loop): the goal scenes' still frames at full resolution and the sample
distance each needs for VTK GPU's error in the peer run (docs/performance.md, "Result"): CT composite at 2
voxels, CT MIP at 8, MRI composite at 1 (the CT phantom at 256, as the peer run has it). Per (scene, size,
distance): the median over `--repeats` warm frames of the process's CPU time per frame (llvmpipe's
threads included: steady under load, and what an idle machine's two cores spend) and of the wall time,
and the samples per second that CPU time gives (the rays' samples from the box's entry to its exit at
that step, bench.march_rate.exact_samples, an upper bound as served: skipping and early termination take
fewer), over the CPU time divided by the cores, as bench.march_rate counts (its bare march: 229 M/s sum
only, 143 M/s with a TF and compositing on this host).

`--against DIR`: a second renderer whose programs are built from the shader tree DIR (for instance
`git archive main shaders | tar -x -C /tmp/base` then `--against /tmp/base/shaders`), its frames
interleaved with this tree's (A B A B ...), so both see the same load; prints the ratio of the CPU
medians (this tree / DIR) and the largest pixel difference between the two frames. `--reference`: also
each tree's error (RMSE over RGB of the 8-bit frame) against the converged float64 reference at a
quarter voxel, as the peer run measures it (for changes that trade accuracy).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

import numpy as np

from bench.march_rate import exact_samples
from bench.peer import quantise, rgb_rmse
from bench.run import GLBench, load_bench
from bench.scenes import MRI_PATH, scene_of
from server.core.reference import render_reference
from server.render import programs
from server.render.plan import build_plan
from server.render.shaders import SHADER_DIR
from server.render.shaders import load as load_shader

# (scene, sample distance in voxels): the still frame reaching VTK GPU's error in the peer run
GOAL_POINTS = (("ct_composite", 2.0), ("ct_mip", 8.0), ("mri_composite", 1.0))


class ShaderRoot:
    """Which shader tree programs.load reads: the renderers compile on the GL thread, one call at a time,
    so switching it around a call decides which tree that call's programs come from."""

    def __init__(self) -> None:
        self.root = SHADER_DIR
        programs.load = lambda entry, defines=None: load_shader(entry, defines, root=self.root)


def measure(points: list[tuple[str, float]], sizes: list[int], repeats: int = 9, ct_size: int = 256,
            against: Path | None = None, reference: bool = False) -> list[dict]:
    """One row per (scene, voxels, size): per tree ("this", and "against" when given) the medians of CPU
    and wall ms per frame and the samples per CPU second; with two trees the CPU ratio and the largest
    pixel difference; with `reference` each tree's RMSE."""
    roots = ShaderRoot()
    _, scenes, volumes = load_bench(ct_size, MRI_PATH, ",".join(sorted({s for s, _ in points})))
    by = {s.name: s for s in scenes}
    gl = GLBench()
    trees = {"this": (gl.renderer, SHADER_DIR)}
    rows = []
    cores = os.cpu_count() or 1
    try:
        if against is not None:
            from server.render.renderer import Renderer

            roots.root = against.resolve()
            try:
                trees["against"] = (gl.gl.call(lambda ctx: Renderer(ctx, gl.settings), timeout=600),
                                    roots.root)
            finally:
                roots.root = SHADER_DIR
        for name, dv in points:
            bs = by[name]
            vol = volumes[bs.volume]
            h = min(vol.geometry.spacing)
            for size in sizes:
                plan = build_plan(scene_of({**bs.scene, "width": size, "height": size,
                                            "sample_distance": dv * h, "format": "npy"}), vol, gl.settings)
                variants = set()

                def frame(tree: str, plan=plan, vol=vol,
                          variants=variants) -> tuple[np.ndarray, float, float]:
                    renderer, root = trees[tree]
                    roots.root = root
                    try:
                        c, t = time.process_time(), time.perf_counter()
                        drawn = gl.gl.call(lambda ctx: renderer.draw(vol, plan), timeout=600)
                        variants.add(drawn.variant)
                        return drawn.image, (time.perf_counter() - t) * 1e3, (time.process_time() - c) * 1e3
                    finally:
                        roots.root = SHADER_DIR

                last = {t: frame(t)[0] for t in trees}  # warm-up (and compile)
                wall: dict[str, list[float]] = {t: [] for t in trees}
                cpu: dict[str, list[float]] = {t: [] for t in trees}
                for _ in range(repeats):
                    for t in trees:
                        last[t], w, c = frame(t)
                        wall[t].append(w)
                        cpu[t].append(c)
                n = exact_samples(plan, vol)
                row: dict = {"scene": name, "size": size, "voxels": dv, "variant": ",".join(sorted(variants)),
                             "samples": n}
                for t in trees:
                    c = statistics.median(cpu[t])
                    row[t] = {"cpu_ms": c, "wall_ms": statistics.median(wall[t]),
                              "samples_per_s": n / (c / 1e3 / cores)}
                if len(trees) > 1:
                    row["cpu_ratio"] = row["this"]["cpu_ms"] / row["against"]["cpu_ms"]
                    row["max_diff"] = float(np.max(np.abs(last["this"] - last["against"])))
                if reference:
                    ref = render_reference(vol.data, vol.geometry,
                                           scene_of({**bs.scene, "width": size, "height": size}), step=h / 4)
                    for t in trees:
                        row[t]["rmse"] = rgb_rmse(quantise(last[t][..., :3]), ref)
                rows.append(row)
                print_row(row, list(trees))
    finally:
        if "against" in trees:
            gl.gl.call(lambda ctx: trees["against"][0].release())
        gl.close()
    return rows


def print_row(row: dict, trees: list[str]) -> None:
    """Prints one row as it is measured (a long run shows its progress)."""
    cells = [f"{row[t]['cpu_ms']:16.1f} {row[t]['wall_ms']:8.1f} {row[t]['samples_per_s'] / 1e6:11.1f}"
             for t in trees]
    extra = f"  {row['cpu_ratio']:16.3f}  {row['max_diff']:10.2e}" if "cpu_ratio" in row else ""
    if "rmse" in row["this"]:
        extra += "  rmse " + " ".join(f"{row[t]['rmse']:.3e}" for t in trees)
    print(f"{row['scene']:16} {row['size']:5d} {row['voxels']:4g} " + " ".join(cells) + extra
          + f"  {row['variant']}", flush=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.inner_loop", description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", default="192,512", help="frame sizes, comma-separated")
    ap.add_argument("--points", default=",".join(f"{s}:{d:g}" for s, d in GOAL_POINTS),
                    help="scene:voxels pairs, comma-separated")
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--ct-size", type=int, default=256)
    ap.add_argument("--against", type=Path, default=None, help="a shader tree to compare with (A/B)")
    ap.add_argument("--reference", action="store_true",
                    help="also the RMSE of each tree's 8-bit frame against the converged reference (h/4)")
    args = ap.parse_args(argv)
    points = [(p.split(":")[0], float(p.split(":")[1])) for p in args.points.split(",")]
    trees = ["this"] + (["against"] if args.against is not None else [])
    load0 = os.getloadavg()[0]
    print(f"{'scene':16} {'size':>5} {'vox':>4} " + " ".join(
        f"{t + ' cpu ms':>16} {'wall ms':>8} {'M samples/s':>11}" for t in trees)
        + ("  cpu this/against  max |diff|" if len(trees) > 1 else "") + "  variant")
    measure(points, [int(s) for s in args.sizes.split(",")], args.repeats, args.ct_size, args.against,
            args.reference)
    print(f"(median of {args.repeats} warm frames; CT phantom {args.ct_size}; load {load0:.2f} -> "
          f"{os.getloadavg()[0]:.2f}; {os.cpu_count()} cores)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
