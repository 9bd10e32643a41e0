"""`voxcast-load`: N concurrent clients for a bounded time against a running service, or one it starts.

Each client loops over a weighted mix of requests (renders, probes, slices, uploads) until the time is up.
The table reports, per kind: requests, throughput, p50/p99 latency, and answers by status (503s are the
bounded render queue shedding load, as designed). The server's resident memory is read before, at peak and
after a settle pause (from /proc when this tool started the service; else from its /metrics). Results go
to a JSON file. Traffic goes only to the given URL (loopback by default).
"""

from __future__ import annotations

import argparse
import asyncio
import io
import json
import random
import tempfile
import time
from collections import Counter, defaultdict
from pathlib import Path

import httpx
import numpy as np

MIX = {"render": 4, "probe": 3, "slice": 2, "upload": 1}


def _scene(vol: dict, size: int) -> dict:
    lo, hi = vol["range"]
    n = np.asarray(vol["dims"]) - 1
    centre = np.asarray(vol["origin"]) + np.asarray(vol["direction"]) @ (np.asarray(vol["spacing"]) * n / 2)
    extent = float(np.linalg.norm(np.asarray(vol["spacing"]) * n))
    return {
        "width": size, "height": size,
        "camera": {"position": (centre + [0, 2 * extent, 0]).tolist(), "target": centre.tolist(),
                   "up": [0, 0, 1]},
        "transfer_function": {"color": [[lo, 0, 0, 0], [hi, 1, 1, 1]],
                              "opacity": [[lo, 0], [lo + 0.3 * (hi - lo), 0], [hi, 0.6]]},
        "format": "jpeg",
    }


def _npy(arr: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, arr)
    return buf.getvalue()


def _rss_from_proc(pid: int, field: str = "VmRSS") -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith(field + ":"):
                return int(line.split()[1]) * 1024
    except OSError:
        return None
    return None


async def _rss_from_metrics(client: httpx.AsyncClient) -> int | None:
    try:
        text = (await client.get("/metrics")).text
    except httpx.HTTPError:
        return None
    for line in text.splitlines():
        if line.startswith("process_resident_memory_bytes "):
            return int(float(line.split()[1]))
    return None


async def _client(client, vol, deadline, size, rng, results):
    kinds, weights = zip(*MIX.items())
    small = _npy(np.random.default_rng(0).integers(0, 255, (16, 16, 16), dtype=np.uint8))
    while time.monotonic() < deadline:
        kind = rng.choices(kinds, weights)[0]
        t0 = time.perf_counter()
        try:
            if kind == "render":
                r = await client.post(f"/volumes/{vol['id']}/render", json=_scene(vol, size))
            elif kind == "probe":
                pts = (np.asarray(vol["origin"]) + rng.random() * 50).tolist()
                r = await client.post(f"/volumes/{vol['id']}/probe", json={"points": [pts] * 100})
            elif kind == "slice":
                r = await client.get(f"/volumes/{vol['id']}/slice", params={"axis": rng.choice("ijk")})
            else:
                r = await client.post("/volumes", files={"file": ("load.npy", small)})
                if r.status_code == 201:
                    await client.delete(f"/volumes/{r.json()['id']}")
            status = r.status_code
        except httpx.HTTPError as exc:
            status = type(exc).__name__
        results.append((kind, status, time.perf_counter() - t0))
        if status == 503:
            await asyncio.sleep(0.05)


def _pct(values: list[float], q: float) -> float:
    if not values:
        return float("nan")
    return float(np.percentile(values, q)) * 1000


async def run(url: str, clients: int, seconds: float, size: int, pid: int | None, seed: int,
              warmup: float = 5.0) -> dict:
    limits = httpx.Limits(max_connections=clients + 2)
    async with httpx.AsyncClient(base_url=url, timeout=120, limits=limits) as client:
        vols = (await client.get("/volumes")).json()
        if not vols:
            raise SystemExit("the service has no volume to render; upload one or start it with the demo "
                             "volume")
        vol = vols[0]
        rss = (lambda: _rss_from_proc(pid)) if pid else None
        if warmup > 0:  # textures, programs and caches are made once: the baseline is what follows them
            rng = random.Random(seed - 1)
            await asyncio.gather(*(_client(client, vol, time.monotonic() + warmup, size, rng, [])
                                   for _ in range(clients)))
            await asyncio.sleep(1.0)
        before = rss() if rss else await _rss_from_metrics(client)
        results: list = []
        peak = before or 0

        async def sample_memory():
            nonlocal peak
            while True:
                cur = rss() if rss else await _rss_from_metrics(client)
                peak = max(peak, cur or 0)
                await asyncio.sleep(0.25)

        sampler = asyncio.create_task(sample_memory())
        t0 = time.monotonic()
        rngs = [random.Random(seed + i) for i in range(clients)]
        await asyncio.gather(*(_client(client, vol, t0 + seconds, size, rngs[i], results)
                               for i in range(clients)))
        elapsed = time.monotonic() - t0
        sampler.cancel()
        await asyncio.sleep(3.0)  # let the server settle before reading its memory again
        after = rss() if rss else await _rss_from_metrics(client)

    by_kind: dict[str, list] = defaultdict(list)
    for kind, status, dt in results:
        by_kind[kind].append((status, dt))
    table = {}
    for kind in MIX:
        rows = by_kind.get(kind, [])
        ok = [dt for s, dt in rows if s in (200, 201)]
        table[kind] = {
            "requests": len(rows),
            "per_s": len(rows) / elapsed,
            "p50_ms": _pct(ok, 50),
            "p99_ms": _pct(ok, 99),
            "statuses": dict(Counter(str(s) for s, _ in rows)),
        }
    return {"url": url, "clients": clients, "seconds": elapsed, "warmup_s": warmup, "render_size": size,
            "kinds": table,
            "rss_bytes": {"before": before, "peak": peak, "after": after}}


def print_table(res: dict) -> None:
    print(f"\n{res['clients']} clients for {res['seconds']:.1f} s against {res['url']} "
          f"(renders {res['render_size']}x{res['render_size']} jpeg)\n")
    print(f"{'kind':8} {'requests':>8} {'per s':>7} {'p50 ms':>8} {'p99 ms':>8}  statuses")
    for kind, row in res["kinds"].items():
        print(f"{kind:8} {row['requests']:8d} {row['per_s']:7.1f} {row['p50_ms']:8.1f} {row['p99_ms']:8.1f}  "
              f"{json.dumps(row['statuses'])}")
    m = res["rss_bytes"]
    fmt = lambda b: "n/a" if not b else f"{b / 2**20:.0f} MiB"  # noqa: E731
    print(f"\nserver RSS: before {fmt(m['before'])} (after {res['warmup_s']:g} s warm-up), peak "
          f"{fmt(m['peak'])}, after {fmt(m['after'])} (3 s after the last request)")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="voxcast-load", description=__doc__.splitlines()[0])
    p.add_argument("--url",
                   help="a running service; default: start one on a free loopback port with the demo")
    p.add_argument("--clients", type=int, default=8)
    p.add_argument("--seconds", type=float, default=20.0)
    p.add_argument("--size", type=int, default=256, help="render width and height")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--warmup", type=float, default=5.0, help="seconds of the same mix before the baseline")
    p.add_argument("--out", type=Path, default=Path("bench-results/load.json"))
    args = p.parse_args(argv)
    if args.clients < 1 or args.seconds <= 0 or args.seconds > 3600:
        p.error("--clients must be >= 1 and --seconds in (0, 3600]")

    svc = None
    if args.url is None:
        from bench.service import Service

        svc = Service(Path(tempfile.mkdtemp(prefix="voxcast-load-")) / "data").start()
        url, pid = svc.url, svc.proc.pid
    else:
        url, pid = args.url, None
    try:
        res = asyncio.run(run(url, args.clients, args.seconds, args.size, pid, args.seed, args.warmup))
    finally:
        if svc:
            svc.stop()
    print_table(res)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=2))
    print(f"results: {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
