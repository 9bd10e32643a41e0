"""Where the time of a render request goes: `python -m bench.request_cost` (issue #20's table).

Starts the real service (`voxcast serve`, a subprocess on a free loopback port, its embedded Colin27 demo
head) and sends POST /volumes/{id}/render of the benchmark's MRI composite scene (bench/scenes.py) at
8x8, 64x64, 192x192 and 512x512 pixels and sample distances of 8, 2 and 1 voxels, `format: npy`, over
one kept-alive connection (stdlib http.client: the least client-side work). Per cell, after warm-up
requests, the median over `repeats` requests of:
- wall: the client's time from sending the request to having read the whole body;
- render: the render's own Server-Timing (`render;dur`: draw + read-back on the GL thread);
- fixed: wall - render, what a request costs outside the GL render (HTTP, validation, the plan, the GL
  thread's queue, encoding, headers, the client's parsing); the 8x8 d=8 cell is the issue's
  "per-request fixed cost";
- cpu: the service process's CPU time per request (all its threads, from /proc), which load inflates far
  less than wall time.
Prints the issue's table and writes request_cost.json (with the machine's load before and after).

`--against TREE` measures a second checkout (e.g. main's, to see what a change did) in the same run: its
service starts beside this one and every request goes to both, alternately and in alternating order, so
both see the same load; each cell is printed for both trees with their ratio (this tree / TREE), and the
CPU is taken around each request of each service (its idle threads take none).

`--profile SIZE` instead samples the service with py-spy (the `bench` extra) while one client sends
SIZE x SIZE renders for `--seconds`, and prints where each thread's busy time goes per request (the event
loop, the worker threads, the GL thread): the functions with the most samples, idle waits left out.
"""

from __future__ import annotations

import argparse
import collections
import http.client
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench.scenes import camera_for, mri_head

SIZES = (8, 64, 192, 512)
DISTANCES_VOXELS = (8.0, 2.0, 1.0)
MRI_TF = {"color": [[0, 0, 0, 0], [60, 0.9, 0.6, 0.5], [120, 1, 0.9, 0.8], [255, 1, 1, 1]],
          "opacity": [[0, 0], [30, 0], [70, 0.05], [140, 0.15], [255, 0.5]], "unit_distance": 1.0}


def process_cpu_s(pid: int) -> float:
    """CPU seconds of another process, all its threads, to the nanosecond (Linux: the process's CPU-time
    clock, clock_getcpuclockid(pid); /proc's utime and stime count 10 ms ticks)."""
    return time.clock_gettime(((~pid) << 3) | 2)


def server_timing(header: str, name: str = "render") -> float:
    for part in header.split(","):
        key, _, rest = part.strip().partition(";")
        if key == name:
            return float(rest.split("dur=", 1)[1])
    raise ValueError(f"no {name} in Server-Timing {header!r}")


class Client:
    """One kept-alive HTTP/1.1 connection to the service."""

    def __init__(self, port: int):
        self.conn = http.client.HTTPConnection("127.0.0.1", port, timeout=600)

    def get_json(self, path: str):
        self.conn.request("GET", path)
        resp = self.conn.getresponse()
        body = resp.read()
        if resp.status != 200:
            raise RuntimeError(f"GET {path}: {resp.status} {body[:300]!r}")
        return json.loads(body)

    def render(self, volume_id: str, body: bytes) -> tuple[float, float, int]:
        """(wall ms, Server-Timing render ms, body bytes) of one render request."""
        try:
            return self._render(volume_id, body)
        except (BrokenPipeError, ConnectionResetError, http.client.RemoteDisconnected):
            self.conn.close()  # closed by the service after 5 s idle (uvicorn's keep-alive): reconnect
            return self._render(volume_id, body)

    def _render(self, volume_id: str, body: bytes) -> tuple[float, float, int]:
        t = time.perf_counter()
        self.conn.request("POST", f"/volumes/{volume_id}/render", body,
                          {"Content-Type": "application/json"})
        resp = self.conn.getresponse()
        data = resp.read()
        wall = (time.perf_counter() - t) * 1e3
        if resp.status != 200:
            raise RuntimeError(f"render: {resp.status} {data[:300]!r}")
        return wall, server_timing(resp.getheader("Server-Timing", "")), len(data)

    def close(self) -> None:
        self.conn.close()


def demo_id(client: Client) -> str:
    listed = client.get_json("/volumes")
    items = listed["volumes"] if isinstance(listed, dict) else listed
    return next(v["id"] for v in items if "demo" in v.get("name", ""))


def measure(client: Client, pid: int, volume_id: str, scene: dict, repeats: int, warmup: int = 2) -> dict:
    body = json.dumps(scene).encode()
    for _ in range(warmup):
        client.render(volume_id, body)
    walls, renders = [], []
    c = process_cpu_s(pid)
    for _ in range(repeats):
        wall, render, nbytes = client.render(volume_id, body)
        walls.append(wall)
        renders.append(render)
    cpu = (process_cpu_s(pid) - c) * 1e3 / repeats
    fixed = [w - r for w, r in zip(walls, renders)]
    return {"wall_ms": statistics.median(walls), "render_ms": statistics.median(renders),
            "fixed_ms": statistics.median(fixed), "service_cpu_ms": cpu, "bytes": nbytes,
            "wall_all": walls, "render_all": renders}


def measure_pair(clients: list[Client], pids: list[int], vids: list[str], scene: dict, repeats: int,
                 warmup: int = 2) -> list[dict]:
    """`measure` for two services at once: each repeat renders on both, the first one alternating."""
    body = json.dumps(scene).encode()
    for _ in range(warmup):
        for client, vid in zip(clients, vids):
            client.render(vid, body)
    walls, renders, cpus = ([[], []] for _ in range(3))
    for i in range(repeats):
        for k in ((0, 1) if i % 2 == 0 else (1, 0)):
            c = process_cpu_s(pids[k])
            wall, render, nbytes = clients[k].render(vids[k], body)
            cpus[k].append((process_cpu_s(pids[k]) - c) * 1e3)
            walls[k].append(wall)
            renders[k].append(render)
    return [{"wall_ms": statistics.median(walls[k]), "render_ms": statistics.median(renders[k]),
             "fixed_ms": statistics.median([w - r for w, r in zip(walls[k], renders[k])]),
             "service_cpu_ms": statistics.mean(cpus[k]), "bytes": nbytes, "wall_all": walls[k],
             "render_all": renders[k]} for k in (0, 1)]


def mri_scene(size: int, d_voxels: float, camera: dict) -> dict:
    return {"width": size, "height": size, "camera": camera, "transfer_function": MRI_TF,
            "sample_distance": d_voxels * 1.0, "format": "npy"}  # Colin27: 1 mm spacing


def run(repeats: int, sizes=SIZES, distances=DISTANCES_VOXELS, service=None,
        volume_id: str | None = None) -> dict:
    """The table's cells; starts (and stops) the service unless one (bench.service.Service) is given, and
    renders its demo head unless `volume_id` names the Colin27 volume there."""
    from bench.service import Service

    own = service is None
    if own:
        service = Service(Path(tempfile.mkdtemp(prefix="voxcast-cost-")) / "data").start(timeout=300)
        service.wait_programs()  # no shader build between the measured requests
    load_before = os.getloadavg()
    client = Client(service.port)
    try:
        vid = volume_id or demo_id(client)
        camera = camera_for(mri_head())
        cells = []
        for size in sizes:
            for dv in distances:
                cell = {"size": size, "d_voxels": dv,
                        **measure(client, service.proc.pid, vid, mri_scene(size, dv, camera), repeats)}
                cells.append(cell)
        return {"cells": cells, "load_before": load_before, "load_after": os.getloadavg(),
                "repeats": repeats}
    finally:
        client.close()
        if own:
            service.stop()


def run_against(tree: Path, repeats: int, sizes=SIZES, distances=DISTANCES_VOXELS) -> dict:
    """This checkout's service and `tree`'s, measured request by request in turn (module docstring)."""
    from bench.service import Service

    root = Path(tempfile.mkdtemp(prefix="voxcast-cost-"))
    services = [Service(root / "this" / "data"), Service(root / "against" / "data", tree=tree)]
    clients: list[Client] = []
    try:
        for service in services:
            service.start(timeout=300)
        for service in services:
            service.wait_programs()
        load_before = os.getloadavg()
        clients = [Client(service.port) for service in services]
        vids = [demo_id(client) for client in clients]
        camera = camera_for(mri_head())
        cells: list[list[dict]] = [[], []]
        for size in sizes:
            for dv in distances:
                scene = mri_scene(size, dv, camera)
                pair = measure_pair(clients, [s.proc.pid for s in services], vids, scene, repeats)
                for k in (0, 1):
                    cells[k].append({"size": size, "d_voxels": dv, **pair[k]})
        load_after = os.getloadavg()
        return {"cells": cells[0], "load_before": load_before, "load_after": load_after, "repeats": repeats,
                "against": {"tree": str(tree), "cells": cells[1], "load_before": load_before,
                            "load_after": load_after, "repeats": repeats}}
    finally:
        for client in clients:
            client.close()
        for service in services:
            service.stop()


def ratios(result: dict) -> str:
    """Per cell, this tree's wall, fixed and CPU over the other tree's."""
    other = {(c["size"], c["d_voxels"]): c for c in result["against"]["cells"]}
    lines = ["| frame | sample distance | wall | fixed | cpu |", "| --- | --- | --- | --- | --- |"]
    for c in result["cells"]:
        o = other[(c["size"], c["d_voxels"])]
        r = [c[k] / o[k] for k in ("wall_ms", "fixed_ms", "service_cpu_ms")]
        lines.append(f"| {c['size']}x{c['size']} | {c['d_voxels']:g} voxels | {r[0]:.2f} | {r[1]:.2f} | "
                     f"{r[2]:.2f} |")
    return "\n".join(lines)


def fixed_cost(result: dict) -> dict:
    """The smallest cell (8x8 at the coarsest step): the per-request fixed cost."""
    c = min(result["cells"], key=lambda c: (c["size"], -c["d_voxels"]))
    return {"size": c["size"], "d_voxels": c["d_voxels"], "fixed_ms": c["fixed_ms"], "wall_ms": c["wall_ms"],
            "render_ms": c["render_ms"], "service_cpu_ms": c["service_cpu_ms"]}


def table(result: dict) -> str:
    ds = sorted({c["d_voxels"] for c in result["cells"]}, reverse=True)
    sizes = sorted({c["size"] for c in result["cells"]})
    by = {(c["size"], c["d_voxels"]): c for c in result["cells"]}
    lines = ["| frame | " + " | ".join(f"sample distance {d:g} voxels" for d in ds) + " |",
             "| --- |" + " --- |" * len(ds)]
    for s in sizes:
        row = [f"{s}x{s}"]
        for d in ds:
            c = by[(s, d)]
            row.append(f"{c['wall_ms']:.1f} / {c['render_ms']:.1f} ms (fixed {c['fixed_ms']:.1f}, "
                       f"cpu {c['service_cpu_ms']:.1f})")
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


# leaf frames of a thread that waits (py-spy --idle samples them too): not the service's work
IDLE_LEAVES = ("Runner.run", "wait (threading", "select (selectors", "get (queue", "_worker (concurrent")


def profile(size: int, seconds: float, rate: int = 500, top: int = 25) -> str:
    """py-spy samples of the service while one client renders size x size frames (module docstring)."""
    from bench.service import Service

    spy = shutil.which("py-spy") or str(Path(sys.executable).with_name("py-spy"))
    if not Path(spy).exists():
        raise SystemExit("--profile needs py-spy (the `bench` extra: pip install -e '.[bench]')")
    service = Service(Path(tempfile.mkdtemp(prefix="voxcast-prof-")) / "data").start(timeout=300)
    service.wait_programs()
    client = Client(service.port)
    out = Path(tempfile.mkdtemp(prefix="voxcast-prof-")) / "stacks.txt"
    try:
        vid = demo_id(client)
        body = json.dumps(mri_scene(size, 8.0, camera_for(mri_head()))).encode()
        for _ in range(5):
            client.render(vid, body)
        rec = subprocess.Popen([spy, "record", "--pid", str(service.proc.pid), "--format", "raw", "-o",
                                str(out),
                                "--rate", str(rate), "--threads", "--idle", "--nonblocking"],
                               stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
        time.sleep(1.0)
        n, t = 0, time.perf_counter()
        while time.perf_counter() - t < seconds:
            client.render(vid, body)
            n += 1
        rec.send_signal(2)
        rec.wait(60)
    finally:
        client.close()
        service.stop()
    busy: collections.Counter = collections.Counter()
    incl: collections.Counter = collections.Counter()
    for line in out.read_text().splitlines():
        stack, _, count = line.rpartition(" ")
        frames = stack.split(";")
        if any(w in frames[-1] for w in IDLE_LEAVES):
            continue
        thread = re.sub(r"_?\d+$", "", frames[0].rsplit(": ", 1)[-1].strip())  # asyncio_3 -> asyncio
        busy[thread] += int(count)
        for f in {re.sub(r":\d+\)", ")", f) for f in frames[1:]}:
            incl[(thread, f)] += int(count)
    per = 1e3 / rate / n  # ms of one thread per request, per sample
    lines = [f"{n} renders of {size}x{size} in {seconds:g} s under py-spy ({rate} Hz); busy ms per request:"]
    lines += [f"  {th}: {c * per:.3f} ms" for th, c in busy.most_common()]
    lines.append("functions (inclusive ms per request, by thread):")
    lines += [f"  {c * per:7.3f}  {th:12.12} {f[:110]}" for (th, f), c in incl.most_common(top * 3)
              if "/server/" in f or "server/" in f][:top]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.request_cost", description=__doc__.split("\n\n")[0])
    p.add_argument("--repeats", type=int, default=20, help="timed requests per cell (median)")
    p.add_argument("--sizes", default=",".join(map(str, SIZES)))
    p.add_argument("--distances", default=",".join(f"{d:g}" for d in DISTANCES_VOXELS))
    p.add_argument("--out", type=Path, default=Path("bench-results"))
    p.add_argument("--profile", type=int, default=None, metavar="SIZE",
                   help="profile the service with py-spy at SIZE x SIZE instead (module docstring)")
    p.add_argument("--seconds", type=float, default=10.0, help="--profile: how long")
    p.add_argument("--against", type=Path, default=None, metavar="TREE",
                   help="also measure checkout TREE's service, request by request in turn (module docstring)")
    args = p.parse_args(argv)
    if args.profile:
        print(profile(args.profile, args.seconds))
        return 0
    sizes, distances = [int(s) for s in args.sizes.split(",")], [float(d) for d in args.distances.split(",")]
    if args.against:
        result = run_against(args.against.resolve(), args.repeats, sizes, distances)
    else:
        result = run(args.repeats, sizes, distances)
    print("Colin27 MRI composite, format npy; wall time of one request / the render's Server-Timing "
          "(medians; fixed = wall - render; cpu = the service's CPU ms per request)")
    print(table(result))
    if args.against:
        print(f"\nthe same requests, in turn, to the service of {args.against}:")
        print(table(result["against"]))
        print("\nthis tree / that one:")
        print(ratios(result))
    f = fixed_cost(result)
    print(f"per-request fixed cost at {f['size']}x{f['size']}, d={f['d_voxels']:g}: {f['fixed_ms']:.2f} ms "
          f"(load {result['load_before'][0]:.2f} -> {result['load_after'][0]:.2f})")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "request_cost.json").write_text(json.dumps(result, indent=1))
    print(f"wrote {args.out / 'request_cost.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
