"""The `--peer` run of the benchmark: voxcast against VTK's CPU and GPU mappers at equal error.

See bench/peer.py for the rules (8-bit frames, RGB RMSE, fastest warm frames, Pareto fronts, the common
error level). Writes peer.json and prints a Markdown table (the one docs/performance.md shows).
"""

from __future__ import annotations

import json
import os
import platform
import time

import numpy as np

from bench.peer import VTKPeer, pareto, quantise, rgb_rmse, time_at_error, vtk_version, warm_min
from bench.scenes import scene_of
from server.core.reference import render_reference
from server.core.scene import Scene

PEER_SCENES = ("ct_composite", "ct_composite_shaded", "ct_mip", "mri_composite", "mri_composite_shaded")
# voxcast's curves: (label, Scene.quality, Scene.resolution_scale), every one a setting a client can ask
# for. The scales match VTK's image sample distances (VTK_IMAGE_SAMPLE). (A precomputed-gradient curve
# was measured here and its path removed from the service: docs/performance.md.)
VOXCAST_CURVES = (("voxcast_still", "still", None),
                  ("voxcast_interactive", "interactive", None),  # resolution scale 0.5
                  ("voxcast_interactive_s4", "interactive", 0.25),
                  ("voxcast_interactive_s8", "interactive", 0.125))
SERVICE_CURVES = tuple(label for label, _, _ in VOXCAST_CURVES)
VTK_IMAGE_SAMPLE = (1.0, 2.0, 4.0, 8.0)  # VTK's ImageSampleDistance: 1 / voxcast's resolution_scale
# The common level sits this much above the larger of the two error floors: at the floor itself the
# time would be that of whichever noisy point happens to be lowest.
LEVEL_ABOVE_FLOOR = 1.1


def voxcast_frame(gl, vol, scene: Scene, repeats: int) -> tuple[np.ndarray, float, float]:
    """voxcast's frame, fastest warm wall ms and least CPU ms."""
    from server.render.plan import build_plan

    plan = build_plan(scene, vol, gl.settings)

    def frame():
        c = time.process_time()
        img, ms = gl.gl.call(lambda ctx: gl.renderer.render(vol, plan), timeout=600)
        return img.astype(np.float64), ms, (time.process_time() - c) * 1e3

    img, _, ms, cpu = warm_min(frame, repeats)
    return img, ms, cpu


def machine() -> str:
    cpu = platform.processor() or "?"
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return f"{cpu}, {os.cpu_count()} logical CPUs, {platform.system()} {platform.release()}"


def run_peer(args) -> int:
    version = vtk_version()
    if version is None:
        print("the peer comparison needs VTK: pip install 'voxcast[peer]' (or pip install vtk)")
        return 2
    from bench.run import GLBench, load_bench

    size = args.size or 512
    kinds = [k for k in args.peer.split(",") if k]
    distances = [float(d) for d in args.peer_distances.split(",")]
    vols, scenes, volumes = load_bench(args.ct_size, args.mri, args.scenes or ",".join(PEER_SCENES))

    gl = GLBench()
    peers = {k: VTKPeer(k, size, size) for k in kinds}
    meta = {"machine": machine(), "voxcast_gl": gl.device, "vtk": version, "size": size,
            "repeats": args.repeats, "ref_voxel_fraction": args.ref_voxel_fraction,
            "distances_voxels": distances,
            "vtk_window": {k: p.window_class for k, p in peers.items()},
            "volumes": {k: list(v.data.shape[::-1]) for k, v in vols.items()}}
    print(f"machine: {meta['machine']}\nvoxcast GL: {gl.device}; VTK {version} "
          f"({', '.join(f'{k}: {p.window_class}' for k, p in peers.items())}); {size}x{size}", flush=True)
    results = []
    try:
        for bs in scenes:
            vol, bvol = volumes[bs.volume], vols[bs.volume]
            h = min(vol.geometry.spacing)
            base = {**bs.scene, "width": size, "height": size, "samples_per_pixel": 1, "format": "npy"}
            t = time.perf_counter()
            ref = render_reference(vol.data, vol.geometry, scene_of(base),
                                   step=h / args.ref_voxel_fraction)
            entry = {"scene": bs.name, "reference_seconds": time.perf_counter() - t, "points": {}}
            print(f"{bs.name}: reference in {entry['reference_seconds']:.0f} s", flush=True)
            pts = entry["points"]
            for label, quality, scale in VOXCAST_CURVES:
                pts[label] = []
                for dv in distances:
                    sc = scene_of({**base, "sample_distance": dv * h, "quality": quality,
                                               "resolution_scale": scale})
                    img, ms, cpu = voxcast_frame(gl, vol, sc, args.repeats)
                    err = rgb_rmse(quantise(img[..., :3]), ref)
                    pts[label].append({"d_voxels": dv, "ms": ms, "cpu_ms": cpu, "rmse": err})
                    print(f"  {label:21} d={dv:<5g} {ms:8.1f} ms {cpu:8.1f} cpu-ms  rmse {err:.2e}",
                          flush=True)
            for kind, peer in peers.items():
                pts[f"vtk_{kind}"] = []
                for isd, dv in ((isd, dv) for isd in VTK_IMAGE_SAMPLE for dv in distances):
                    sc = scene_of({**base, "sample_distance": dv * h})
                    try:
                        peer.setup(bs.volume, bvol.data, bvol.geometry, sc, dv * h, isd)
                    except ValueError as exc:
                        print(f"  vtk_{kind}: {exc}")
                        break
                    img, first, ms, cpu = warm_min(peer.frame, args.repeats)
                    err = rgb_rmse(img, ref)
                    pts[f"vtk_{kind}"].append({"d_voxels": dv, "image_sample_distance": isd, "ms": ms,
                                               "cpu_ms": cpu, "first_ms": first, "rmse": err})
                    print(f"  vtk_{kind:3} isd={isd:g} d={dv:<5g} {ms:8.1f} ms {cpu:8.1f} cpu-ms  "
                          f"rmse {err:.2e}  "
                          f"(first {first:.0f} ms)", flush=True)
            entry["pairs"] = compare(pts, args.peer_error)
            entry["pairs_cpu"] = compare(pts, args.peer_error, key="cpu_ms")
            results.append(entry)
    finally:
        gl.close()
        for p in peers.values():
            p.close()
    print()
    print("wall time, fastest warm frame:")
    print(table(results, kinds))
    print("\nCPU time per frame (all threads of the process):")
    print(table(results, kinds, "pairs_cpu", "cpu-ms"))
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "peer.json").write_text(json.dumps({"meta": meta, "scenes": results}, indent=1))
    print(f"wrote {args.out / 'peer.json'}")
    return 0


def compare(pts: dict[str, list[dict]], level: float | None = None, key: str = "ms") -> dict[str, dict]:
    """Per VTK mapper: the error level (given, or LEVEL_ABOVE_FLOOR times the larger of the two renderers'
    smallest errors) and the time each needs there (voxcast: its service settings, and still only)."""
    out = {}
    curves = {k: [(p["rmse"], p[key]) for p in v] for k, v in pts.items() if v}
    service = [p for k in SERVICE_CURVES for p in curves.get(k, [])]
    for k, curve in curves.items():
        if not k.startswith("vtk_") or not service:
            continue
        e = level or LEVEL_ABOVE_FLOOR * max(min(e for e, _ in curve), min(e for e, _ in service))
        # the same ratio at every point of the peer's own Pareto front that voxcast reaches too
        along = [t / vox for pe, t in pareto(curve) if (vox := time_at_error(service, pe))]
        out[k] = {"level": e, "voxcast_ms": time_at_error(service, e),
                  "voxcast_still_ms": time_at_error(curves.get("voxcast_still", []), e),
                  "peer_ms": time_at_error(curve, e),
                  "ratio_along_peer_front": [min(along), max(along)] if along else None}
    return out


def table(results: list[dict], kinds: list[str], pairs: str = "pairs", unit: str = "ms") -> str:
    head = ["scene"]
    for k in kinds:
        head += [f"RMSE level (vs VTK {k.upper()})", f"voxcast {unit} (still only)",
                 f"VTK {k.upper()} {unit}",
                 "VTK / voxcast", "along VTK's front"]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]

    def ms(v):
        return "not reached" if v is None else f"{v:.0f}"

    for r in results:
        row = [r["scene"]]
        for k in kinds:
            c = r[pairs].get(f"vtk_{k}")
            if c is None:
                row += ["-", "-", "n/a", "-", "-"]
                continue
            vox, peer = c["voxcast_ms"], c["peer_ms"]
            ratio = "-" if not vox or peer is None else f"{peer / vox:.2f}x"
            span = c.get("ratio_along_peer_front")
            row += [f"{c['level']:.2e}", f"{ms(vox)} ({ms(c['voxcast_still_ms'])})", ms(peer),
                    ratio, "-" if not span else f"{span[0]:.1f}x-{span[1]:.1f}x"]
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)
