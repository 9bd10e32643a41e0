"""Interleaved A/B of one render-plan field on the bench scenes' frames, with each frame's error:
`python -m bench.plan_ab FIELD VALUE [VALUE ...] [--scenes ...] [--sizes 192,512] [--scene-json '{...}']`.

For a choice the plan makes (a constant of server/render/plan.py that lands in a RenderPlan field, such
as `termination`, the composite march's early-termination threshold): per (scene, size) the plan the
service builds for the bench scene (plus `--scene-json`'s fields, e.g. '{"quality": "interactive"}'),
then drawn with the field set to each VALUE in turn (A B A B ..., one renderer, one process, so all see
the same load): the median process CPU ms per frame (llvmpipe's threads included), its ratio to the first
value's, the largest pixel difference from the first value's frame, and with `--reference` the RMSE over
RGB of each 8-bit frame against the converged float64 reference at a quarter voxel (as the peer run
measures it). docs/performance.md, "Early termination of interactive frames, and of error_target's", is
`python -m bench.plan_ab termination 1e-4 1e-3 --scene-json '{"quality": "interactive"}' --reference`.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics

import numpy as np

from bench.peer import quantise, rgb_rmse
from bench.run import GLBench, load_bench
from bench.scenes import MRI_PATH, scene_of
from server.core.reference import render_reference
from server.render.plan import RenderPlan, build_plan


def field_value(field: str, text: str):
    """VALUE as the field's type: a float field takes '1e-3'; anything else is read as JSON."""
    kinds = {f.name: f.type for f in dataclasses.fields(RenderPlan)}
    if field not in kinds:
        raise SystemExit(f"RenderPlan has no field {field!r}")
    return float(text) if kinds[field] in (float, "float") else json.loads(text)


def measure(field: str, values: list, scenes: list[str], sizes: list[int], extra: dict | None = None,
            repeats: int = 9, ct_size: int = 256, reference: bool = False) -> list[dict]:
    """One row per (scene, size): per value its median CPU ms, the ratio to the first value's, the largest
    pixel difference from the first value's frame and, with `reference`, its RMSE."""
    _, bench_scenes, volumes = load_bench(ct_size, MRI_PATH, ",".join(scenes))
    by = {s.name: s for s in bench_scenes}
    gl = GLBench()
    rows = []
    try:
        for name in scenes:
            bs = by[name]
            vol = volumes[bs.volume]
            for size in sizes:
                body = {**bs.scene, **(extra or {}), "width": size, "height": size, "format": "npy"}
                base = build_plan(scene_of(body), vol, gl.settings)
                plans = [dataclasses.replace(base, **{field: v}) for v in values]
                last, cpu = gl.cpu_interleaved([(gl.renderer, vol, p) for p in plans], repeats)
                med = [statistics.median(c) for c in cpu]
                row = {"scene": name, "size": size, "field": field, "base_value": getattr(base, field),
                       "values": [{"value": v, "cpu_ms": m, "ratio": m / med[0],
                                   "max_diff": float(np.max(np.abs(img - last[0])))}
                                  for v, m, img in zip(values, med, last, strict=True)]}
                if reference:
                    h = min(vol.geometry.spacing)
                    ref = render_reference(vol.data, vol.geometry, scene_of(body), step=h / 4)
                    for entry, img in zip(row["values"], last, strict=True):
                        entry["rmse"] = rgb_rmse(quantise(img[..., :3]), ref)
                rows.append(row)
                print_row(row)
    finally:
        gl.close()
    return rows


def print_row(row: dict) -> None:
    cells = []
    for v in row["values"]:
        rmse = f", rmse {v['rmse']:.3e}" if "rmse" in v else ""
        value = f"{v['value']:g}" if isinstance(v["value"], float) else json.dumps(v["value"])
        cells.append(f"{row['field']}={value}: {v['cpu_ms']:.1f} ms ({v['ratio']:.3f}{rmse}, "
                     f"max |diff| {v['max_diff']:.1e})")
    print(f"{row['scene']:22s} {row['size']:4d}  " + "  ".join(cells), flush=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("field", help="a RenderPlan field, e.g. termination")
    ap.add_argument("values", nargs="+", help="its values, the first the baseline")
    ap.add_argument("--scenes", default="ct_composite,ct_composite_shaded,mri_composite,mri_composite_shaded")
    ap.add_argument("--sizes", default="192,512")
    ap.add_argument("--scene-json", default="{}", help="Scene fields added to each bench scene")
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--ct-size", type=int, default=256)
    ap.add_argument("--reference", action="store_true", help="also each frame's RMSE (8-bit, float64 ref)")
    args = ap.parse_args(argv)
    measure(args.field, [field_value(args.field, v) for v in args.values], args.scenes.split(","),
            [int(s) for s in args.sizes.split(",")], json.loads(args.scene_json), args.repeats, args.ct_size,
            args.reference)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
