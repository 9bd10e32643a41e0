"""The local cluster (`make cluster`): SeaweedFS + three replicas + HAProxy on loopback, all real processes.

In order: uploads through the balancer; renders of 20 volumes, each volume's on one replica; kill -9 of a
replica under load (renders and uploads), counting every failed request and why; a replica added later
(only the volumes that hash to it move); the store stopped and started again. The figures go to
test-artifacts/cluster-report.json and, with `-s` (as `make cluster` runs it), to the terminal.
"""

from __future__ import annotations

import collections
import concurrent.futures as cf
import json
import signal
import threading
import time

import httpx
import numpy as np
import pytest

from tests.cluster.local import ROOT, HAProxy, SeaweedFS, replica, wait_ready
from tests.conftest import npy_bytes

pytestmark = [pytest.mark.gl, pytest.mark.slow]

N_VOLUMES = 20
SCENE = {"width": 32, "height": 32, "format": "png", "sample_distance": 1.0,
         "camera": {"position": [90, 40, 60], "target": [12, 12, 12], "up": [0, 0, 1]},
         "transfer_function": {"color": [[0, 1, 1, 1]], "opacity": [[0, 0], [255, 0.6]]}}


def volume(i: int) -> np.ndarray:
    """Small distinct volumes: a ball whose radius and value depend on i, in 24^3 samples."""
    k, j, ii = np.mgrid[0:24, 0:24, 0:24]
    r2 = (ii - 12) ** 2 + (j - 12) ** 2 + (k - 12) ** 2
    return np.where(r2 <= (4 + i % 7) ** 2, 60 + 9 * i, 0).astype(np.uint8)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    root = tmp_path_factory.mktemp("cluster")
    store = SeaweedFS(root / "seaweedfs").start()
    replicas = {f"r{i}": replica(root, f"r{i}", store, VOXCAST_DEMO_VOLUME="false") for i in (1, 2, 3)}
    lb = HAProxy(root / "haproxy")
    try:
        with cf.ThreadPoolExecutor(3) as pool:  # their start-ups overlap, as in a rollout
            list(pool.map(lambda svc: svc.start(timeout=240), replicas.values()))
        lb.start({name: svc.port for name, svc in replicas.items()})
        yield root, store, replicas, lb
    finally:
        lb.stop()
        for svc in replicas.values():
            svc.stop(signal.SIGKILL)
        store.kill()


def render_owner(client: httpx.Client, vid: str) -> str:
    r = client.post(f"/volumes/{vid}/render", json=SCENE)
    assert r.status_code == 200, r.text
    return r.headers["x-voxcast-replica"]


def owners(client: httpx.Client, ids: list[str], repeats: int = 3) -> dict[str, set[str]]:
    return {vid: {render_owner(client, vid) for _ in range(repeats)} for vid in ids}


def wait_marked_down(client: httpx.Client, ids: list[str], dead: str, timeout: float = 20) -> None:
    """Until the balancer has marked `dead` down (renders no longer answered by it, no retries needed)."""
    deadline = time.monotonic() + timeout
    while any(dead in s for s in owners(client, ids, 1).values()):
        assert time.monotonic() < deadline
        time.sleep(0.5)


def test_local_cluster(cluster):
    root, store, replicas, lb = cluster
    report: dict = {}
    client = httpx.Client(base_url=lb.url, timeout=60)

    # -- uploads through the balancer --------------------------------------------------------------------
    ids, upload_replicas = [], collections.Counter()
    for i in range(N_VOLUMES):
        r = client.post("/volumes", files={"file": (f"v{i}.npy", npy_bytes(volume(i)))},
                        data={"name": f"v{i}"})
        assert r.status_code == 201, r.text
        ids.append(r.json()["id"])
        upload_replicas[r.headers["x-voxcast-replica"]] += 1
    report["uploads_by_replica"] = dict(upload_replicas)
    assert len(upload_replicas) == 3  # leastconn spreads them
    for svc in replicas.values():  # every replica lists all of them, whichever took the upload
        assert [v["id"] for v in httpx.get(svc.url + "/volumes").json()] == ids

    # -- each volume's renders on one replica ------------------------------------------------------------
    before = owners(client, ids)
    assert all(len(s) == 1 for s in before.values()), before
    placement = {vid: next(iter(s)) for vid, s in before.items()}
    report["volumes_by_replica"] = dict(collections.Counter(placement.values()))
    assert len(set(placement.values())) >= 2, placement  # the hash spreads volumes over replicas
    first = client.post(f"/volumes/{ids[0]}/render", json=SCENE).content
    for svc in replicas.values():  # any replica renders any volume, with the same bytes
        assert httpx.post(f"{svc.url}/volumes/{ids[0]}/render", json=SCENE, timeout=60).content == first

    # -- kill -9 of a replica under load ------------------------------------------------------------------
    victim = collections.Counter(placement.values()).most_common(1)[0][0]
    outcomes: dict[str, collections.Counter] = {k: collections.Counter() for k in ("render", "upload")}
    answered_by: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
    stop = threading.Event()
    lock = threading.Lock()

    def note(kind: str, outcome: str, vid: str | None = None, who: str | None = None) -> None:
        with lock:
            outcomes[kind][outcome] += 1
            if vid and who:
                answered_by[vid][who] += 1

    def renders(seed: int) -> None:
        rng = np.random.default_rng(seed)
        with httpx.Client(base_url=lb.url, timeout=60) as c:
            while not stop.is_set():
                vid = ids[int(rng.integers(N_VOLUMES))]
                try:
                    r = c.post(f"/volumes/{vid}/render", json=SCENE)
                    note("render", str(r.status_code), vid, r.headers.get("x-voxcast-replica"))
                except httpx.HTTPError as exc:
                    note("render", type(exc).__name__)

    big = npy_bytes(np.random.default_rng(9).integers(0, 255, (64, 256, 256), dtype=np.uint8))  # 4 MiB

    def uploads() -> None:
        with httpx.Client(base_url=lb.url, timeout=60) as c:
            while not stop.is_set():
                try:
                    r = c.post("/volumes", files={"file": ("big.npy", big)})
                    note("upload", f"{r.status_code} via {r.headers.get('x-voxcast-replica', 'balancer')}")
                except httpx.HTTPError as exc:
                    note("upload", type(exc).__name__)

    render_workers = 6
    workers = [threading.Thread(target=renders, args=(s,)) for s in range(render_workers)]
    workers += [threading.Thread(target=uploads) for _ in range(2)]
    for w in workers:
        w.start()
    time.sleep(4)
    t_kill = time.monotonic()
    replicas[victim].stop(signal.SIGKILL)
    time.sleep(8)  # the balancer's health check marks it down within ~2 s; load goes on past that
    stop.set()
    for w in workers:
        w.join()
    report["kill_9"] = {"victim": victim, "load_s_after_kill": round(time.monotonic() - t_kill, 1),
                        "renders": dict(outcomes["render"]), "uploads": dict(outcomes["upload"])}
    failed_renders = sum(n for k, n in outcomes["render"].items() if k != "200")
    report["kill_9"]["failed_renders"] = failed_renders
    report["kill_9"]["failed_uploads"] = sum(n for k, n in outcomes["upload"].items()
                                             if not k.startswith("201"))
    # bounded load (hash-balance-factor) sends some renders of a busy replica's volumes elsewhere: how many
    home = sum(c[placement[vid]] for vid, c in answered_by.items() if placement[vid] != victim)
    elsewhere = sum(sum(c.values()) for vid, c in answered_by.items() if placement[vid] != victim) - home
    report["kill_9"]["renders_of_surviving_replicas_volumes"] = {"on_their_replica": home,
                                                                 "diverted": elsewhere}
    # Pure requests are retried on another replica: a dead connection, an empty answer or a 503 never reach
    # the client. What no balancer can resend is an answer the killed replica had already begun to send:
    # the client sees its connection drop mid-answer (a transport error, never an HTTP error status), at
    # most one per render worker (each has one request in flight). CI once saw 1 such render of ~900.
    assert all(k == "200" or not k.isdigit() for k in outcomes["render"]), report
    assert failed_renders <= render_workers, report
    assert outcomes["render"]["200"] > 0 and sum(outcomes["upload"].values()) > 0
    # whatever failed is an upload the killed replica held (at most one per upload worker): the balancer
    # answers 502, or drops the connection while the body is still being sent. Every 201 is stored; a failed
    # one may be too, whole, when the replica was killed after its commit to the store and before its 201
    # left (CI saw one): never partly, and never more than the failures
    failed_uploads = report["kill_9"]["failed_uploads"]
    assert failed_uploads <= 2, report
    stored = sum(n for k, n in outcomes["upload"].items() if k.startswith("201"))
    listed = client.get("/volumes").json()
    assert N_VOLUMES + stored <= len(listed) <= N_VOLUMES + stored + failed_uploads, report
    extra = [v for v in listed if v["name"] not in {f"v{i}" for i in range(N_VOLUMES)}]
    assert all(sorted(v["dims"]) == [64, 256, 256] for v in extra), extra  # each stored upload is whole

    # the dead replica's volumes moved; every other volume stayed where it was (consistent hashing)
    alive = {name: svc for name, svc in replicas.items() if name != victim}
    wait_marked_down(client, ids, victim)
    after_kill = owners(client, ids)
    assert all(len(s) == 1 for s in after_kill.values()), after_kill
    moved = {vid for vid in ids if after_kill[vid] != {placement[vid]}}
    assert moved == {vid for vid in ids if placement[vid] == victim}, (moved, placement)
    report["kill_9"]["volumes_moved"] = len(moved)

    # -- a replica added later: an empty cache fetches what it needs; only the volumes it takes move ------
    newcomer = replica(root, "r4", store, VOXCAST_DEMO_VOLUME="false").start(timeout=240)
    wait_ready(newcomer.url)
    replicas["r4"] = newcomer
    lb.reload({**{name: svc.port for name, svc in alive.items()}, "r4": newcomer.port})
    placement = {vid: next(iter(s)) for vid, s in after_kill.items()}
    with_r4 = owners(client, ids)
    assert all(len(s) == 1 for s in with_r4.values()), with_r4
    moved = {vid for vid in ids if with_r4[vid] != {placement[vid]}}
    assert moved and all(with_r4[vid] == {"r4"} for vid in moved), with_r4
    by_replica = collections.Counter(next(iter(s)) for s in with_r4.values())
    report["replica_added"] = {"volumes_taken_by_r4": len(moved), "volumes_by_replica": dict(by_replica)}

    # -- the store stopped and started again ---------------------------------------------------------------
    store.kill()
    time.sleep(1.5)  # past the TTL: no cached copy can be confirmed any more
    down = collections.Counter()
    for vid in ids:
        r = client.post(f"/volumes/{vid}/render", json=SCENE)
        down[r.status_code] += 1
        assert r.status_code == 503 and r.headers["retry-after"].isdigit(), (r.status_code, r.text)
    assert client.post("/volumes", files={"file": ("v.npy", npy_bytes(volume(0)))}).status_code == 503
    report["store_down"] = {"renders": dict(down)}
    t_up = time.monotonic()
    store.start()
    deadline = t_up + 60
    pending = set(ids)
    while pending:
        assert time.monotonic() < deadline, f"{len(pending)} volumes still failing after the store came back"
        for vid in sorted(pending):
            if client.post(f"/volumes/{vid}/render", json=SCENE).status_code == 200:
                pending.discard(vid)
        time.sleep(0.2)
    report["store_down"]["all_renders_back_after_s"] = round(time.monotonic() - t_up, 1)
    assert client.post("/volumes", files={"file": ("v.npy", npy_bytes(volume(1)))}).status_code == 201

    client.close()
    out = ROOT / "test-artifacts"
    out.mkdir(exist_ok=True)
    (out / "cluster-report.json").write_text(json.dumps(report, indent=2) + "\n")
    print("\nlocal cluster report:\n" + json.dumps(report, indent=2))
