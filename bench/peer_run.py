"""The `--peer` run of the benchmark: voxcast through HTTP against VTK's CPU and GPU mappers at equal error.

`voxcast-bench --peer cpu,gpu` (issue #20's protocol; bench/peer.py has the fairness rules):
- voxcast runs as the service runs: a `voxcast serve` process (bench/service.py) with the benchmark's
  volumes uploaded as .npy, every frame one POST /volumes/{id}/render with `format: npy` through a
  kept-alive HTTP connection; its time is the client's wall time of the whole request, its CPU time
  that of the service process (every thread: the event loop, workers, the GL thread, llvmpipe's) plus
  the client's own, and the render's own Server-Timing is kept beside them;
- every size of `--sizes` (default 192 and 512) in one run;
- `--rounds` rounds, the peers interleaved within each (voxcast, VTK CPU, VTK GPU, then again): per round
  and point, one warm-up frame after the setting changes, then the median of `--repeats` warm frames;
  a point's time is the median of its round medians and its spread (max - min) / median of them;
- the machine's load average before and after, in the output and peer.json;
- the goal of issue #20: at the error VTK's GPU mapper reaches (LEVEL_ABOVE_FLOOR times the larger of
  its and voxcast's smallest errors), voxcast's time over the time VTK's CPU ray caster needs for its
  own best frame (at LEVEL_ABOVE_FLOOR times its smallest error); goal <= 0.5;
- "nothing slower than today": voxcast's render times (Server-Timing, fastest warm frame, the statistic the
  earlier runs kept) against the previous run's (`--previous`, default docs/performance-peer.json) at
  the same scene, size, setting and step, where that run has them;
- beside it, the per-request fixed cost (bench/request_cost.py at 8x8) and the march's samples per second
  against a bare march (bench/march_rate.py).
Writes peer.json and prints the Markdown tables docs/performance.md shows.
"""

from __future__ import annotations

import http.client
import io
import json
import os
import platform
import statistics
import tempfile
import time
import typing
from pathlib import Path

import numpy as np

from bench.peer import VTKPeer, pareto, quantise, rgb_rmse, time_at_error, vtk_version
from bench.scenes import BenchVolume, scene_of
from server.api.schemas import Scene as SceneBody
from server.core.reference import render_reference

PEER_SCENES = ("ct_composite", "mri_composite", "mri_composite_shaded", "ct_mip")
# voxcast's curves: (label, extra Scene fields), every one a setting a client can ask for. The scales
# match VTK's image sample distances (VTK_IMAGE_SAMPLE).
VOXCAST_CURVES = (("voxcast_still", {"quality": "still"}),
                  ("voxcast_interactive", {"quality": "interactive"}),  # resolution scale 0.5
                  ("voxcast_interactive_s4", {"quality": "interactive", "resolution_scale": 0.25}),
                  ("voxcast_interactive_s8", {"quality": "interactive", "resolution_scale": 0.125}))
# The service's error-controlled frames (issue #20, levers 2-3): sample_distance null and an RMSE target,
# still and interactive; curves of their own when the Scene has the field.
ERROR_TARGETS = (3e-2, 1e-2, 3e-3, 1e-3)
VTK_IMAGE_SAMPLE = (1.0, 2.0, 4.0, 8.0)  # VTK's ImageSampleDistance: 1 / voxcast's resolution_scale
# The common level sits this much above the larger of the two error floors: at the floor itself the
# time would be that of whichever noisy point happens to be lowest.
LEVEL_ABOVE_FLOOR = 1.1
GOAL_RATIO = 0.5  # issue #20: at most half VTK CPU's time
PREVIOUS = Path(__file__).resolve().parent.parent / "docs" / "performance-peer.json"


def service_cpu_clock(pid: int) -> int:
    """The CPU-time clock of another process (all its threads; Linux: clock_getcpuclockid(pid))."""
    return ((~pid) << 3) | 2


class HTTPVoxcast:
    """The service under test, through one kept-alive connection."""

    def __init__(self, service):
        self.service = service
        self.conn = http.client.HTTPConnection("127.0.0.1", service.port, timeout=600)
        self.clock = service_cpu_clock(service.proc.pid)

    def upload(self, bvol: BenchVolume) -> str:
        import httpx

        buf = io.BytesIO()
        np.save(buf, bvol.data, allow_pickle=False)
        g = bvol.geometry
        form = {"name": bvol.name, "spacing": json.dumps(list(g.spacing)),
                "origin": json.dumps(list(g.origin)),
                "direction": json.dumps([list(r) for r in g.direction])}
        r = httpx.post(f"{self.service.url}/volumes", files={"file": (f"{bvol.name}.npy", buf.getvalue())},
                       data=form, timeout=600)
        r.raise_for_status()
        return r.json()["id"]

    def frame(self, volume_id: str, body: bytes) -> dict:
        """One render request: image (float64 H x W x 4), wall ms, CPU ms (service + client), render ms."""
        try:
            return self._frame(volume_id, body)
        except (BrokenPipeError, ConnectionResetError, http.client.RemoteDisconnected):
            # the service closes a connection idle for 5 s (uvicorn's keep-alive), e.g. while the
            # reference renders: a new one, and this frame again
            self.conn.close()
            return self._frame(volume_id, body)

    def _frame(self, volume_id: str, body: bytes) -> dict:
        c0, s0, t0 = time.process_time(), time.clock_gettime(self.clock), time.perf_counter()
        self.conn.request("POST", f"/volumes/{volume_id}/render", body, {"Content-Type": "application/json"})
        resp = self.conn.getresponse()
        data = resp.read()
        if resp.status != 200:
            raise RuntimeError(f"render: {resp.status} {data[:500]!r}")
        img = np.load(io.BytesIO(data), allow_pickle=False)
        wall = (time.perf_counter() - t0) * 1e3
        cpu = (time.clock_gettime(self.clock) - s0 + time.process_time() - c0) * 1e3
        timing = dict(p.strip().split(";dur=") for p in resp.getheader("Server-Timing", "").split(",")
                      if ";dur=" in p)
        return {"img": img.astype(np.float64), "ms": wall, "cpu_ms": cpu,
                "render_ms": float(timing["render"]),
                "sample_distance": resp.getheader("X-Sample-Distance"),
                "sample_distance_max": resp.getheader("X-Sample-Distance-Max")}

    def close(self) -> None:
        self.conn.close()


def march_paths() -> tuple[str, ...]:
    """The march's shader stages this service offers (Settings.march, VOXCAST_MARCH), fragment first."""
    from server.config import Settings

    field = Settings.model_fields.get("march")
    if field is None:
        return ("fragment",)
    return tuple(sorted(typing.get_args(field.annotation), key=lambda m: m != "fragment"))


def machine() -> str:
    cpu = platform.processor() or "?"
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return f"{cpu}, {os.cpu_count()} logical CPUs, {platform.system()} {platform.release()}"


def load() -> list[float]:
    return [round(v, 2) for v in os.getloadavg()]


def voxcast_settings(distances: list[float], h: float) -> list[tuple[str, dict, dict]]:
    """(curve, point description, Scene fields) of every voxcast point."""
    out = []
    for label, extra in VOXCAST_CURVES:
        for dv in distances:
            out.append((label, {"d_voxels": dv}, {**extra, "sample_distance": dv * h}))
    if "error_target" in SceneBody.model_fields:
        for e in ERROR_TARGETS:  # per-brick steps (lever 2), and with half the rays the refine pass (3)
            out.append(("voxcast_error_target", {"error_target": e},
                        {"quality": "still", "sample_distance": None, "error_target": e}))
            out.append(("voxcast_error_target_interactive", {"error_target": e},
                        {"quality": "interactive", "sample_distance": None, "error_target": e}))
    return out


def timed(frames: list[dict], keys=("ms", "cpu_ms", "render_ms")) -> dict:
    return {k: statistics.median(f[k] for f in frames) for k in keys if k in frames[0]} | {
        f"{k}_all": [round(f[k], 3) for f in frames] for k in keys if k in frames[0]}


def aggregate(point: dict) -> dict:
    """A point's rounds -> median of the round medians, spread across rounds, fastest frame."""
    rounds = point.pop("rounds")
    out = dict(point, rounds=rounds)
    for k in ("ms", "cpu_ms", "render_ms"):
        if k not in rounds[0]:
            continue
        meds = [r[k] for r in rounds]
        m = statistics.median(meds)
        out[k] = m
        out[f"{k}_spread"] = (max(meds) - min(meds)) / m if m > 0 else 0.0
        out[f"{k}_min"] = min(min(r[f"{k}_all"]) for r in rounds)
    return out


def run_peer(args) -> int:
    version = vtk_version()
    if version is None:
        print("the peer comparison needs VTK: pip install 'voxcast[peer]' (or pip install vtk)")
        return 2
    from bench.march_rate import march_rates
    from bench.request_cost import fixed_cost
    from bench.request_cost import run as request_cost
    from bench.run import load_bench
    from bench.service import Service

    sizes = [int(s) for s in args.sizes.split(",")] if args.sizes else [args.size or 192, 512]
    kinds = [k for k in args.peer.split(",") if k]
    distances = [float(d) for d in args.peer_distances.split(",")]
    vols, scenes, volumes = load_bench(args.ct_size, args.mri, args.scenes or ",".join(PEER_SCENES))
    load_start = load()
    t_start = time.perf_counter()
    tmp = Path(tempfile.mkdtemp(prefix="voxcast-peer-"))
    # one service per march path (the compute path's frames are extra rows, "compute_still")
    paths = march_paths() if args.compute else ("fragment",)
    services = {m: Service(tmp / m / "data", env={"VOXCAST_DEMO_VOLUME": "false", "VOXCAST_MARCH": m})
                for m in paths}
    results: list[dict] = []
    try:
        for svc in services.values():
            svc.start(timeout=600)
        waited = {m: svc.wait_programs() for m, svc in services.items()}
        voxes = {m: HTTPVoxcast(svc) for m, svc in services.items()}
        service = services["fragment"]
        ids = {m: {name: v.upload(b) for name, b in vols.items()} for m, v in voxes.items()}
        meta = {"machine": machine(), "vtk": version, "sizes": sizes, "repeats": args.repeats,
                "rounds": args.rounds, "ref_voxel_fraction": args.ref_voxel_fraction,
                "distances_voxels": distances, "through": "HTTP, format npy (bench/peer_run.py)",
                "march_paths": list(paths), "programs_built_s": waited,
                "volumes": {k: list(v.data.shape[::-1]) for k, v in vols.items()}, "load_start": load_start}
        print(f"machine: {meta['machine']}; VTK {version}; sizes {sizes}; {args.rounds} rounds x "
              f"{args.repeats} warm frames; load {load_start}", flush=True)
        for size in sizes:
            peers = {k: VTKPeer(k, size, size) for k in kinds}
            try:
                for bs in scenes:
                    results.append(run_scene(args, bs, size, vols[bs.volume], volumes[bs.volume],
                                             {m: i[bs.volume] for m, i in ids.items()}, voxes, peers,
                                             distances))
                    args.out.mkdir(parents=True, exist_ok=True)  # what is done so far, should the run stop
                    (args.out / "peer.partial.json").write_text(json.dumps({"meta": meta, "scenes": results}))
            finally:
                for p in peers.values():
                    p.close()
        meta["voxcast_gl"] = service_gl(service)
        for v in voxes.values():
            v.close()
        # issue 20's "where the time goes" table, on the same service (bench/request_cost.py)
        cost = request_cost(20, service=service, volume_id=ids["fragment"].get("mri_ch2"))
        meta["request_cost"] = cost
        meta["fixed_cost"] = fixed_cost(cost)
    finally:
        for svc in services.values():
            svc.stop()
    meta["march_rates"] = march_rates()
    meta["load_end"] = load()
    meta["seconds"] = time.perf_counter() - t_start
    previous = json.loads(args.previous.read_text()) if args.previous and args.previous.exists() else None
    report = render_report(results, kinds, meta, previous)
    print(report)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "peer.json").write_text(json.dumps({"meta": meta, "scenes": results}, indent=1))
    (args.out / "peer.md").write_text(report + "\n")
    print(f"wrote {args.out / 'peer.json'} and {args.out / 'peer.md'}")
    return 0


def service_gl(service) -> str:
    import httpx

    info = httpx.get(f"{service.url}/healthz", timeout=30).json()
    gl = info.get("gl", info)
    return str(gl.get("gl_renderer", "?")) if isinstance(gl, dict) else "?"


def run_scene(args, bs, size: int, bvol: BenchVolume, vol, volume_ids: dict[str, str],
              voxes: dict[str, HTTPVoxcast], peers: dict[str, VTKPeer], distances: list[float]) -> dict:
    h = min(vol.geometry.spacing)
    base = {**bs.scene, "width": size, "height": size, "samples_per_pixel": 1, "format": "npy"}
    t = time.perf_counter()
    ref = render_reference(vol.data, vol.geometry, scene_of(base), step=h / args.ref_voxel_fraction)
    entry = {"scene": bs.name, "size": size, "reference_seconds": time.perf_counter() - t, "points": {}}
    print(f"{bs.name} {size}x{size}: reference in {entry['reference_seconds']:.0f} s (load {load()})",
          flush=True)
    vox_points = [("fragment", label, desc, json.dumps({**base, **fields}).encode())
                  for label, desc, fields in voxcast_settings(distances, h)]
    vox_points += [(m, f"{m}_still", {"d_voxels": dv},
                    json.dumps({**base, "sample_distance": dv * h}).encode())
                   for m in voxes if m != "fragment" for dv in distances]
    vtk_points = [(isd, dv) for isd in VTK_IMAGE_SAMPLE for dv in distances]
    acc: dict[str, list[dict]] = {}
    for r in range(args.rounds):
        # A B A B: every peer once per round, in the same order, so slow drifts of the machine's load
        # touch all of them alike
        for m, label, desc, body in vox_points:
            vox, volume_id = voxes[m], volume_ids[m]
            vox.frame(volume_id, body)  # warm-up: this setting's first frame
            frames = [vox.frame(volume_id, body) for _ in range(args.repeats)]
            if r == 0:
                f = frames[-1]
                acc.setdefault(label, []).append(
                    {**desc, "rmse": rgb_rmse(quantise(f["img"][..., :3]), ref),
                     "x_sample_distance": f["sample_distance"],
                     "x_sample_distance_max": f["sample_distance_max"],
                     "rounds": []})
            point = next(p for p in acc[label] if all(p.get(k) == v for k, v in desc.items()))
            point["rounds"].append(timed(frames))
        for kind, peer in peers.items():
            label = f"vtk_{kind}"
            for j, (isd, dv) in enumerate(vtk_points):
                sc = scene_of({**base, "sample_distance": dv * h})
                try:
                    peer.setup(bs.volume, bvol.data, bvol.geometry, sc, dv * h, isd)
                except ValueError as exc:
                    print(f"  {label}: {exc}")
                    break
                img, first, _ = peer.frame()  # warm-up
                frames = []
                for _ in range(args.repeats):
                    img, ms, cpu = peer.frame()
                    frames.append({"ms": ms, "cpu_ms": cpu})
                if r == 0:
                    acc.setdefault(label, []).append({"d_voxels": dv, "image_sample_distance": isd,
                                                      "rmse": rgb_rmse(img, ref), "first_ms": first,
                                                      "rounds": []})
                acc[label][j]["rounds"].append(timed(frames))
        print(f"  round {r + 1}/{args.rounds} done (load {load()})", flush=True)
    for label, pts in acc.items():
        entry["points"][label] = [aggregate(p) for p in pts]
        for p in entry["points"][label]:
            what = " ".join(f"{k}={p[k]:g}" for k in ("image_sample_distance", "d_voxels", "error_target")
                            if k in p)
            print(f"  {label:24} {what:22} {p['ms']:8.1f} ms (+-{100 * p['ms_spread'] / 2:.0f} %) "
                  f"{p['cpu_ms']:8.1f} cpu-ms  rmse {p['rmse']:.2e}", flush=True)
    entry["pairs"] = compare(entry["points"])
    entry["pairs_cpu"] = compare(entry["points"], key="cpu_ms")
    entry["goal"] = goal(entry["points"])
    entry["goal_cpu"] = goal(entry["points"], key="cpu_ms")
    return entry


def curve(pts: dict, labels, key: str) -> list[tuple[float, float]]:
    return [(p["rmse"], p[key]) for k in labels for p in pts.get(k, [])]


def voxcast_labels(pts: dict) -> list[str]:
    return [k for k in pts if k.startswith("voxcast")]


def goal(pts: dict, key: str = "ms") -> dict | None:
    """Issue #20's goal: voxcast's time at the error VTK's GPU mapper reaches over VTK CPU's time for its
    own best frame."""
    if not pts.get("vtk_gpu") or not pts.get("vtk_cpu"):
        return None
    vox = curve(pts, voxcast_labels(pts), key)
    gpu, cpu = curve(pts, ["vtk_gpu"], key), curve(pts, ["vtk_cpu"], key)
    level = LEVEL_ABOVE_FLOOR * max(min(e for e, _ in gpu), min(e for e, _ in vox))
    cpu_level = LEVEL_ABOVE_FLOOR * min(e for e, _ in cpu)
    v, c = time_at_error(vox, level), time_at_error(cpu, cpu_level)
    still = time_at_error(curve(pts, ["voxcast_still"], key), level)
    compute = time_at_error(curve(pts, ["compute_still"], key), level) if "compute_still" in pts else None
    with_render = [k for k in voxcast_labels(pts) if all("render_ms" in p for p in pts[k])]
    render = (time_at_error(curve(pts, with_render, "render_ms"), level)
              if key == "ms" and with_render else None)
    # the floor: voxcast's cheapest full-resolution still frame at any error (its coarsest step), against
    # the goal's time; over 1, no choice of step can meet the goal at this size on this host
    floor = min(pts.get("voxcast_still", []), key=lambda p: p[key], default=None)
    return {"level": level, "voxcast": v, "voxcast_render": render, "voxcast_still": still,
            "compute_still": compute,
            "vtk_cpu_level": cpu_level, "vtk_cpu": c,
            "vtk_gpu": time_at_error(gpu, level),
            "ratio": v / c if v and c else None, "met": bool(v and c and v / c <= GOAL_RATIO),
            "floor": None if floor is None or not c else {
                "d_voxels": floor.get("d_voxels"), "ms": floor[key], "rmse": floor["rmse"],
                "rmse_over_level": floor["rmse"] / level, "over_goal": floor[key] / (GOAL_RATIO * c)}}


def compare(pts: dict[str, list[dict]], key: str = "ms") -> dict[str, dict]:
    """Per VTK mapper: the common error level (LEVEL_ABOVE_FLOOR times the larger of the two renderers'
    smallest errors) and the time each needs there (voxcast: its service settings, and still only)."""
    out = {}
    service = curve(pts, voxcast_labels(pts), key)
    for k, points in pts.items():
        if not k.startswith("vtk_") or not points or not service:
            continue
        peer = curve(pts, [k], key)
        e = LEVEL_ABOVE_FLOOR * max(min(e for e, _ in peer), min(e for e, _ in service))
        along = [t / vox for pe, t in pareto(peer) if (vox := time_at_error(service, pe))]
        out[k] = {"level": e, "voxcast_ms": time_at_error(service, e),
                  "voxcast_still_ms": time_at_error(curve(pts, ["voxcast_still"], key), e),
                  "peer_ms": time_at_error(peer, e),
                  "ratio_along_peer_front": [min(along), max(along)] if along else None}
    return out


def versus_previous(entry: dict, previous: dict | None) -> dict | None:
    """voxcast's render ms (fastest warm frame) over the previous run's at the same curve and step; and its
    Pareto front at each of the previous front's errors (the service's curves)."""
    if previous is None:
        return None
    size = previous.get("meta", {}).get("size")
    old = next((s for s in previous["scenes"]
                if s["scene"] == entry["scene"] and s.get("size", size) == entry["size"]), None)
    if old is None:
        return None
    ratios = []
    for label, pts in entry["points"].items():
        if not label.startswith("voxcast"):
            continue
        before = {p["d_voxels"]: p for p in old["points"].get(label, []) if "d_voxels" in p}
        for p in pts:
            q = before.get(p.get("d_voxels"))
            if q is not None and "render_ms_min" in p:
                ratios.append((p["render_ms_min"] / q["ms"], label, p["d_voxels"]))
    old_front = [(p["rmse"], p["ms"]) for k, v in old["points"].items() if k.startswith("voxcast") for p in v]
    new_front = curve(entry["points"], voxcast_labels(entry["points"]), "render_ms_min")
    front = [t / t_old for e, t_old in pareto(old_front) if (t := time_at_error(new_front, e))]
    worst = max(ratios) if ratios else None
    return {"worst_point": worst, "points": len(ratios),
            "front_ratio": [min(front), max(front)] if front else None}


def cost_table(cost: dict) -> str:
    from bench.request_cost import table

    return table(cost)


def render_report(results: list[dict], kinds: list[str], meta: dict, previous: dict | None) -> str:
    def ms(v):
        return "not reached" if v is None else f"{v:.1f}" if v < 10 else f"{v:.0f}"

    out = []
    fc, rates = meta.get("fixed_cost"), meta.get("march_rates") or {}
    out.append(f"load average {meta['load_start']} at the start, {meta['load_end']} at the end; "
               f"{meta['seconds'] / 60:.1f} min; {meta['rounds']} rounds x {meta['repeats']} warm frames "
               f"(median per round, median of rounds)")
    if fc:
        out.append(f"per-request fixed cost (8x8, d = 8 voxels, through HTTP): {fc['fixed_ms']:.2f} ms "
                   f"(request {fc['wall_ms']:.2f} ms, render {fc['render_ms']:.2f} ms)")
    if rates:
        out.append("march samples/s (bench/march_rate.py, CPU time / cores): "
                   + ", ".join(f"{k} {v / 1e6:.0f} M" for k, v in rates.items()))
    if meta.get("request_cost"):
        out += ["", ("Where the time of a request goes (Colin27 MRI composite, npy; wall / render ms, "
                "bench/request_cost.py):"), "", cost_table(meta["request_cost"])]
    out.append("")
    out.append("Goal (issue #20): at VTK GPU's error, voxcast's time / VTK CPU's time for its best frame "
               f"<= {GOAL_RATIO} (wall ms through HTTP; CPU ms in brackets)")
    out.append("")
    out.append("| scene | size | VTK GPU's error | voxcast ms (still only) [cpu] | of it the render | "
               "compute path still ms | VTK CPU ms (its RMSE) [cpu] | voxcast / VTK CPU [cpu] | met (else: "
               "x to go) |")
    out.append("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in results:
        g, gc = r.get("goal"), r.get("goal_cpu")
        if not g:
            continue
        ratio = "-" if g["ratio"] is None else f"{g['ratio']:.2f}"
        ratio_cpu = "-" if not gc or gc["ratio"] is None else f"{gc['ratio']:.2f}"
        togo = "yes" if g["met"] else ("-" if g["ratio"] is None else f"no ({g['ratio'] / GOAL_RATIO:.1f}x)")
        out.append(f"| {r['scene']} | {r['size']} | {g['level']:.2e} | {ms(g['voxcast'])} "
                   f"({ms(g['voxcast_still'])}) [{ms(gc['voxcast'])}] | {ms(g['voxcast_render'])} | "
                   f"{'-' if g['compute_still'] is None else ms(g['compute_still'])} | "
                   f"{ms(g['vtk_cpu'])} ({g['vtk_cpu_level'] / LEVEL_ABOVE_FLOOR:.2e}) "
                   f"[{ms(gc['vtk_cpu'])}] | {ratio} [{ratio_cpu}] | {togo} |")
    floors = [(r, r["goal"]["floor"]) for r in results if r.get("goal") and r["goal"].get("floor")]
    if floors:
        out.append("")
        out.append(f"The floor: voxcast's cheapest still frame (its coarsest step, any error) against the "
                   f"goal's time ({GOAL_RATIO} x VTK CPU's); over 1, no step meets the goal at that size "
                   f"here (wall ms):")
        out.append("")
        out.append("| scene | size | goal's ms | cheapest still frame ms (voxels a step) | its RMSE / "
                   "level | its ms / goal's |")
        out.append("| --- | --- | ---: | ---: | ---: | ---: |")
        for r, f in floors:
            out.append(f"| {r['scene']} | {r['size']} | {ms(GOAL_RATIO * r['goal']['vtk_cpu'])} | "
                       f"{ms(f['ms'])} ({f['d_voxels']:g}) | {f['rmse_over_level']:.1f} | "
                       f"{f['over_goal']:.2f} |")
    for pairs, unit in (("pairs", "ms"), ("pairs_cpu", "cpu-ms")):
        out.append("")
        out.append(f"At equal error with each VTK mapper ({unit}):")
        out.append("")
        head = ["scene", "size"]
        for k in kinds:
            head += [f"RMSE level (vs VTK {k.upper()})", f"voxcast {unit} (still only)",
                     f"VTK {k.upper()} {unit}", "VTK / voxcast", "along VTK's front"]
        out.append("| " + " | ".join(head) + " |")
        out.append("|" + " --- |" * len(head))
        for r in results:
            row = [r["scene"], str(r["size"])]
            for k in kinds:
                c = r[pairs].get(f"vtk_{k}")
                if c is None:
                    row += ["-", "-", "n/a", "-", "-"]
                    continue
                vox, peer = c["voxcast_ms"], c["peer_ms"]
                span = c.get("ratio_along_peer_front")
                row += [f"{c['level']:.2e}", f"{ms(vox)} ({ms(c['voxcast_still_ms'])})", ms(peer),
                        "-" if not vox or peer is None else f"{peer / vox:.2f}x",
                        "-" if not span else f"{span[0]:.1f}x-{span[1]:.1f}x"]
            out.append("| " + " | ".join(row) + " |")
    if previous is not None:
        out.append("")
        out.append("voxcast against the previous run (render ms, fastest warm frame, same setting and step; "
                   "> 1 is slower now):")
        out.append("")
        out.append("| scene | size | points compared | slowest point now / before | front now / before |")
        out.append("| --- | --- | --- | --- | --- |")
        for r in results:
            v = versus_previous(r, previous)
            if v is None or not v["points"]:
                continue
            w = v["worst_point"]
            f = v["front_ratio"]
            out.append(f"| {r['scene']} | {r['size']} | {v['points']} | {w[0]:.2f} ({w[1]}, d {w[2]:g}) | "
                       f"{'-' if not f else f'{f[0]:.2f}-{f[1]:.2f}'} |")
    spread = [p["ms_spread"] for r in results for v in r["points"].values() for p in v]
    if spread:
        out.append("")
        out.append(f"spread across rounds ((max - min) / median of the round medians): median "
                   f"{100 * statistics.median(spread):.0f} %, largest {100 * max(spread):.0f} %")
    return "\n".join(out)
