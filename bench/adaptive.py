"""`python -m bench.adaptive`: error and time of `error_target` (per-brick adaptive steps) against the fixed
step at equal error, on the benchmark scenes, printed as a table and written to adaptive.json.

Per scene and image size:
- the truth: the GL renderer itself at a fixed step of min(spacing) / `--truth-voxel-fraction` (32 by
  default), without early termination; its own error against the float64 reference is what
  tests/gl/test_adaptive.py bounds at small sizes (a float64 reference at 512 x 512 would take hours here);
- the fixed step: sample distances `--distances` (voxels of the smallest spacing) with the service's other
  defaults (pre-integration, jitter);
- adaptive: the service's default scene with `error_target` at each of `--targets`.
Every point's error is the RMSE over R, G, B and A of the float32 frame against the truth (what
error_target bounds). Time: process CPU time per frame (the GL thread and llvmpipe's workers are in this
process), the median of `--repeats` warm frames taken INTERLEAVED over all the points of a scene (round
robin), so a change in the machine's load hits every point alike; the load average is printed.
"At equal error": the CPU time of the service's present settings interpolated (log-log, along their
error-vs-time front) at the error the error_target frame reached: for full-resolution frames the fixed
step's front, for refined ones the fixed step's and uniform reduced resolution's together (the sweep's
coarsest point where the frame's error is beyond it); ratio = present / error_target (> 1: faster).
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from bench.run import GLBench, load_bench
from bench.scenes import MRI_PATH, SHADING, camera_for, ct_phantom, mri_head, scene_of
from server.volumes.model import Geometry, Volume

SCENES = "ct_composite,mri_composite,ct_composite_shaded,ct_mip"

# The calibration scenes of server/core/adaptive.py's ATTENUATION (tests/gl/test_adaptive.py holds each
# under its targets against the float64 reference; `--calibration` prints their margins)
SIZE = 40
CT_TF = {"color": [[-1000, 0, 0, 0], [-100, 0.8, 0.45, 0.3], [100, 0.95, 0.75, 0.6], [300, 1, 1, 0.95]],
         "opacity": [[-1000, 0], [-200, 0], [20, 0.02], [80, 0.03], [250, 0.3], [1200, 0.8]],
         "unit_distance": 1.0}
MRI_TF = {"color": [[0, 0, 0, 0], [60, 0.9, 0.6, 0.5], [120, 1, 0.9, 0.8], [255, 1, 1, 1]],
          "opacity": [[0, 0], [30, 0], [70, 0.05], [140, 0.15], [255, 0.5]], "unit_distance": 1.0}
MIP_TF = {"color": [[-1000, 0, 0, 0], [1800, 1, 1, 1]], "opacity": [[-1000, 0], [1800, 1]]}
BLOB_TF = {"color": [[0, 1, 0.7, 0.5], [200, 1, 1, 1]], "opacity": [[0, 0], [40, 0], [120, 0.3], [200, 0.6]]}


def _volume(name: str, data: np.ndarray, geometry: Geometry) -> Volume:
    return Volume(f"adaptive-{name}", name, np.ascontiguousarray(data), geometry)


def calibration_volumes() -> dict:
    """The error model's calibration volumes (server/core/adaptive.py): name -> (Volume, camera)."""
    ct, mri = ct_phantom(48), mri_head()
    k, j, i = (np.mgrid[0:40, 0:40, 0:40] - 19.5) / 20
    return {
        "ct": (_volume("ct48", ct.data, ct.geometry), camera_for(ct)),
        "mri": (_volume("mri", mri.data, mri.geometry), camera_for(mri)),
        "blob": (_volume("blob", (200 * np.exp(-3 * (i**2 + j**2 + k**2))).astype(np.uint8), Geometry()),
                 {"position": [19.5, -90, 30], "target": [19.5, 19.5, 19.5], "up": [0, 0, 1]}),
    }


CASES = [  # (volume, scene fields, targets)
    ("ct", {"transfer_function": CT_TF}, (3e-3, 1e-3)),  # pre-integrated (a sharp TF)
    ("ct", {"transfer_function": CT_TF, "shading": SHADING}, (1e-2, 3e-3)),
    ("ct", {"transfer_function": MIP_TF, "mode": "mip"}, (3e-3, 1e-3)),
    ("mri", {"transfer_function": MRI_TF}, (3e-3, 1e-3)),  # trapezoid (a smooth TF)
    ("mri", {"transfer_function": MRI_TF, "shading": SHADING}, (1e-2,)),
    ("blob", {"transfer_function": BLOB_TF}, (1e-2, 3e-3, 1e-3)),
    ("blob", {"transfer_function": BLOB_TF, "shading": {}}, (1e-2, 3e-3)),
]




def reference_step(vol: Volume, fields: dict) -> float:
    """The float64 reference's step: an eighth of the smallest spacing (a sixteenth when shaded: first
    order)."""
    return min(vol.geometry.spacing) / (16 if "shading" in fields else 8)


def calibration(targets=(1e-2, 3e-3, 1e-3)) -> None:
    """Each calibration scene at each target against the float64 reference: RMSE, RMSE / target, steps."""
    from server.core.reference import render_reference
    from server.render.plan import build_plan

    gl = GLBench()
    print("| scene | target | RMSE | RMSE / target | steps (voxels) |")
    print("| --- | ---: | ---: | ---: | --- |")
    volumes = calibration_volumes()
    try:
        for name, fields, _ in CASES:
            vol, cam = volumes[name]
            base = {"camera": cam, "width": SIZE, "height": SIZE, "format": "npy", **fields}
            ref = render_reference(vol.data, vol.geometry, scene_of(base), step=reference_step(vol, fields))
            sp = min(vol.geometry.spacing)
            label = f"{name} {fields.get('mode', 'composite')}{' shaded' if 'shading' in fields else ''}"
            for target in targets:
                plan = build_plan(scene_of({**base, "error_target": target}), vol, gl.settings)
                img, _ = gl.gl.call(lambda ctx, p=plan, v=vol: gl.renderer.render(v, p), timeout=600)
                err = rmse(img, ref)
                print(f"| {label} | {target:g} | {err:.2e} | {err / target:.2f} | "
                      f"{plan.sample_distance / sp:g} - {plan.sample_distance_max / sp:g} |", flush=True)
    finally:
        gl.close()



def parse(argv):
    p = argparse.ArgumentParser(prog="python -m bench.adaptive", description=__doc__.split("\n\n")[0])
    p.add_argument("--sizes", default="192,512", help="image widths = heights")
    p.add_argument("--ct-size", type=int, default=128, help="the CT phantom's width (n x n x 0.75 n)")
    p.add_argument("--scenes", default=SCENES)
    p.add_argument("--targets", default="3e-3,1e-3,3e-4", help="error_target values")
    p.add_argument("--distances", default="2,1,0.5,0.25", help="fixed sample distances, voxels")
    p.add_argument("--scales", default="0.5,0.25",
                   help="resolution scales of the reduced (uniform) and refined (image-space adaptive) "
                   "frames")
    p.add_argument("--reduced-distances", default="2,1,0.5", help="fixed sample distances of reduced frames")
    p.add_argument("--truth-voxel-fraction", type=float, default=32.0)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--out", type=Path, default=Path("bench-results"))
    p.add_argument("--summary", type=Path, default=None,
                   help="only print the summary table of an earlier adaptive.json")
    p.add_argument("--calibration", action="store_true",
                   help="only the error model's calibration scenes against the float64 reference")
    return p.parse_args(argv)


def rmse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean((a.astype(np.float64) - b) ** 2)))


def at_equal_error(front: list[tuple[float, float]], err: float) -> float | None:
    """The time of the fixed-step front (error, time) at `err`, log-log interpolated; None outside it."""
    pts = sorted(front)  # by error
    best: list[tuple[float, float]] = []  # Pareto: time falls as error grows
    for e, t in sorted(pts, key=lambda p: p[0]):
        if not best or t < best[-1][1]:
            best.append((e, t))
    for (e0, t0), (e1, t1) in itertools.pairwise(best):
        if e0 <= err <= e1:
            w = (np.log(err) - np.log(e0)) / (np.log(e1) - np.log(e0)) if e1 > e0 else 0.0
            return float(np.exp(np.log(t0) + w * (np.log(t1) - np.log(t0))))
    if best and err >= best[-1][0]:  # beyond the front's coarsest point: that point (an upper bound)
        return best[-1][1]
    return None


def run(args) -> dict:
    from server.render.plan import build_plan

    _, scenes, volumes = load_bench(args.ct_size, MRI_PATH, args.scenes)
    gl = GLBench()
    out = {"device": gl.device, "load_before": os.getloadavg(), "scenes": []}
    try:
        for size in (int(s) for s in args.sizes.split(",")):
            for bs in scenes:
                vol = volumes[bs.volume]
                base = {**bs.scene, "width": size, "height": size}
                spacing = min(vol.geometry.spacing)
                truth_plan = build_plan(scene_of({**base,
                                                  "sample_distance": spacing / args.truth_voxel_fraction}),
                                        vol, gl.settings)
                truth_plan = dataclasses.replace(truth_plan, termination=0.0)
                truth, _ = gl.gl.call(lambda ctx, p=truth_plan, v=vol: gl.renderer.render(v, p), timeout=1200)
                truth = truth.astype(np.float64)
                points = [("fixed", float(d),
                           build_plan(scene_of({**base, "sample_distance": float(d) * spacing}),
                                      vol, gl.settings))
                          for d in args.distances.split(",")]
                points += [("adaptive", float(e),
                            build_plan(scene_of({**base, "error_target": float(e)}), vol, gl.settings))
                           for e in args.targets.split(",")]
                scales = [float(x) for x in args.scales.split(",") if x]
                points += [(f"reduced {s:g}", float(d), build_plan(scene_of(
                    {**base, "resolution_scale": s, "sample_distance": float(d) * spacing}),
                    vol, gl.settings))
                           for s in scales for d in args.reduced_distances.split(",")]
                points += [(f"refined {s:g}", float(e), build_plan(scene_of(
                    {**base, "resolution_scale": s, "error_target": float(e)}), vol, gl.settings))
                           for s in scales for e in args.targets.split(",")]
                rows = []
                for kind, x, plan in points:
                    img, _ = gl.gl.call(lambda ctx, p=plan, v=vol: gl.renderer.render(v, p),
                                        timeout=600)  # warm
                    rows.append({"kind": kind, "x": x, "rmse": rmse(img, truth), "cpu_ms": [], "wall_ms": [],
                                 "step_min_voxels": plan.sample_distance / spacing,
                                 "step_max_voxels": plan.sample_distance_max / spacing,
                                 "levels": (np.bincount(plan.step_levels.ravel()).tolist()
                                            if plan.step_levels is not None else None)})
                for _ in range(args.repeats):  # interleaved: one frame of every point per round
                    for row, (_, _, plan) in zip(rows, points):
                        c, t = time.process_time(), time.perf_counter()
                        gl.gl.call(lambda ctx, p=plan, v=vol: gl.renderer.render(v, p), timeout=600)
                        row["wall_ms"].append((time.perf_counter() - t) * 1e3)
                        row["cpu_ms"].append((time.process_time() - c) * 1e3)
                for r in rows:
                    r["cpu_median"] = statistics.median(r["cpu_ms"])
                    r["wall_median"] = statistics.median(r["wall_ms"])
                compare(rows)
                out["scenes"].append({"scene": bs.name, "size": size, "rows": rows})
                print_scene(out["scenes"][-1], flush=True)
    finally:
        gl.close()
    out["load_after"] = os.getloadavg()
    return out


def compare(rows: list[dict]) -> None:
    """Each error_target row's present CPU time at its error, and the ratio (module docstring)."""
    # the service's present fronts: one fixed step at full resolution (for adaptive), and uniform
    # reduced resolution too (for refined: what `quality: "interactive"` does)
    full = [(r["rmse"], r["cpu_median"]) for r in rows if r["kind"] == "fixed"]
    uniform = full + [(r["rmse"], r["cpu_median"]) for r in rows if r["kind"].startswith("reduced")]
    for r in rows:
        front = full if r["kind"] == "adaptive" else uniform if r["kind"].startswith("refined") else None
        if front is not None:
            present = at_equal_error(front, r["rmse"])
            r["fixed_cpu_at_equal_error"] = present
            r["ratio"] = present / r["cpu_median"] if present else None
            under = [t for e, t in front if e <= r["x"]]  # the cheapest present frame meeting the target
            r["cheapest_under_target"] = min(under) if under else None


def print_scene(s: dict, flush: bool = False) -> None:
    print(f"\n{s['scene']} {s['size']}x{s['size']}")
    print("| setting | steps (voxels) | RMSE | CPU ms | uniform CPU ms at this error | uniform / this |")
    print("| --- | --- | ---: | ---: | ---: | ---: |")
    for r in s["rows"]:
        if r["kind"] == "fixed" or r["kind"].startswith("reduced"):
            scale = "" if r["kind"] == "fixed" else f", scale {r['kind'].split()[1]}"
            name, steps, eq, ratio = f"fixed d = {r['x']:g}{scale}", f"{r['step_min_voxels']:g}", "", ""
        else:
            scale = "" if r["kind"] == "adaptive" else f", refined from scale {r['kind'].split()[1]}"
            name = f"error_target {r['x']:g}{scale}" + (" (over!)" if r["rmse"] > r["x"] else "")
            steps = f"{r['step_min_voxels']:g} - {r['step_max_voxels']:g}"
            eq = f"{r['fixed_cpu_at_equal_error']:.1f}" if r.get("fixed_cpu_at_equal_error") else "-"
            ratio = f"{r['ratio']:.2f}" if r.get("ratio") else "-"
        print(f"| {name} | {steps} | {r['rmse']:.2e} | {r['cpu_median']:.1f} | {eq} | {ratio} |")
    sys.stdout.flush() if flush else None


def summary(out: dict) -> None:
    """One table: every error_target frame beside the cheapest frame of the service's present settings at
    the same error (adaptive: the fixed step at full resolution; refined: that or uniform reduced
    resolution), CPU ms per frame."""
    print("\n| scene | size | error_target | rays from | RMSE | CPU ms | present CPU ms at this error | "
          "present / error_target | cheapest present frame under the target, CPU ms |")
    print("| --- | --- | ---: | --- | ---: | ---: | ---: | ---: | ---: |")
    for s in out["scenes"]:
        compare(s["rows"])
        for r in s["rows"]:
            if r["kind"] == "adaptive" or r["kind"].startswith("refined"):
                rays = "all pixels" if r["kind"] == "adaptive" else f"scale {r['kind'].split()[1]}, refined"
                eq = r.get("fixed_cpu_at_equal_error")
                ratio = f"{r['ratio']:.2f}" if r.get("ratio") else "-"
                cheap = r.get("cheapest_under_target")
                print(f"| {s['scene']} | {s['size']} | {r['x']:g} | {rays} | {r['rmse']:.2e} | "
                      f"{r['cpu_median']:.1f} | {f'{eq:.1f}' if eq else '-'} | "
                      f"{ratio} | {f'{cheap:.1f}' if cheap else '-'} |")


def main(argv: list[str] | None = None) -> int:
    args = parse(sys.argv[1:] if argv is None else argv)
    if args.calibration:
        calibration()
        return 0
    if args.summary:
        summary(json.loads(args.summary.read_text()))
        return 0
    out = run(args)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "adaptive.json").write_text(json.dumps(out, indent=1))
    summary(out)
    print(f"\nload average before {out['load_before']}, after {out['load_after']}; wrote "
          f"{args.out / 'adaptive.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
