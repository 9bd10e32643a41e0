"""Two real `voxcast serve` replicas over one real SeaweedFS behave as one service (issue: scale-out).

An upload through A is listed, probed and rendered by B with the same bytes; a DELETE through A is 404 on B
within the TTL and frees B's texture and cache; with the store down B answers 503 + Retry-After (never 500)
for what it cannot confirm, /readyz says so, /livez and /healthz still answer, and B resumes by itself.
"""

from __future__ import annotations

import signal
import time

import httpx
import numpy as np
import pytest

from tests.cluster.local import replica
from tests.conftest import npy_bytes, sphere_grid

pytestmark = [pytest.mark.gl, pytest.mark.slow]

SCENE = {"width": 48, "height": 48, "format": "npy",
         "camera": {"position": [150, 60, 90], "target": [25, 25, 25], "up": [0, 0, 1]},
         "transfer_function": {"color": [[0, 1, 1, 1]], "opacity": [[0, 0], [255, 0.5]]}}


@pytest.fixture
def pair(s3, tmp_path):
    a = replica(tmp_path, "A", s3, VOXCAST_DEMO_VOLUME="false", VOXCAST_CACHE_TTL_S="1")
    b = replica(tmp_path, "B", s3, VOXCAST_DEMO_VOLUME="false", VOXCAST_CACHE_TTL_S="1")
    a.env["VOXCAST_STORE_URL"] = b.env["VOXCAST_STORE_URL"] = s3.url
    a.start(timeout=180)
    b.start(timeout=180)
    yield a, b
    a.stop(signal.SIGKILL)
    b.stop(signal.SIGKILL)


def gpu_bytes(url: str) -> float:
    text = httpx.get(url + "/metrics").text
    return float(next(line.split()[1] for line in text.splitlines()
                      if line.startswith("voxcast_gpu_texture_bytes ")))


def test_upload_through_a_is_served_by_b_then_deleted_through_a(pair):
    a, b = pair
    arr = sphere_grid(50, 18, 200)
    r = httpx.post(a.url + "/volumes", files={"file": ("s.npy", npy_bytes(arr))}, data={"name": "sphere"})
    assert r.status_code == 201 and r.headers["x-voxcast-replica"] == "A"
    meta = r.json()
    vid = meta["id"]
    listed = httpx.get(b.url + "/volumes")
    assert listed.headers["x-voxcast-replica"] == "B" and listed.json() == [meta]
    assert httpx.get(f"{b.url}/volumes/{vid}").json() == meta
    probe = {"points": [[25, 25, 25], [0, 0, 0], [100, 0, 0]]}
    assert httpx.post(f"{b.url}/volumes/{vid}/probe", json=probe).json()["values"] == [200.0, 0.0, None]
    ra = httpx.post(f"{a.url}/volumes/{vid}/render", json=SCENE, timeout=60)
    rb = httpx.post(f"{b.url}/volumes/{vid}/render", json=SCENE, timeout=60)
    assert ra.status_code == rb.status_code == 200 and ra.content == rb.content  # the same bytes
    frame = np.load(__import__("io").BytesIO(rb.content))
    assert frame[24, 24, 3] > 0.3 and frame[0, 0, 3] == 0  # the sphere in the middle, nothing in the corner
    held = gpu_bytes(b.url)
    assert httpx.get(b.url + "/healthz").json()["store"]["cached_volumes"] == 1

    assert httpx.delete(f"{a.url}/volumes/{vid}").status_code == 204
    t0 = time.monotonic()
    while (code := httpx.get(f"{b.url}/volumes/{vid}").status_code) == 200:
        time.sleep(0.05)
    took = time.monotonic() - t0
    assert code == 404 and took < 1.0 + 0.5, took  # within the TTL (plus a loaded machine's slack)
    assert httpx.post(f"{b.url}/volumes/{vid}/render", json=SCENE).status_code == 404
    deadline = time.monotonic() + 5
    while gpu_bytes(b.url) > held - arr.nbytes:  # B's texture is released on its GL thread
        assert time.monotonic() < deadline, (gpu_bytes(b.url), held)
        time.sleep(0.1)
    health = httpx.get(b.url + "/healthz").json()
    assert health["store"]["cached_volumes"] == 0 and health["store"]["reachable"] is True
    assert httpx.get(b.url + "/volumes").json() == []


def test_store_down_is_503_with_retry_after_and_service_resumes(pair, s3):
    a, b = pair
    ids = []
    for n in (30, 31):
        r = httpx.post(a.url + "/volumes", files={"file": ("s.npy", npy_bytes(sphere_grid(n, 10)))})
        assert r.status_code == 201
        ids.append(r.json()["id"])
    s3.kill()
    deadline = time.monotonic() + 10
    while httpx.get(b.url + "/readyz").status_code == 200:  # B's refresher notices within a TTL or two
        assert time.monotonic() < deadline
        time.sleep(0.1)
    ready = httpx.get(b.url + "/readyz")
    assert ready.status_code == 503 and "store unreachable" in ready.json()["detail"]
    assert httpx.get(b.url + "/livez").status_code == 200
    health = httpx.get(b.url + "/healthz")
    assert health.status_code == 200 and health.json()["store"]["reachable"] is False
    needs_store = [("GET", f"/volumes/{ids[0]}", None), ("POST", f"/volumes/{ids[0]}/render", SCENE),
                   ("GET", "/volumes", None), ("DELETE", f"/volumes/{ids[1]}", None)]
    for method, path, body in needs_store:
        r = httpx.request(method, b.url + path, json=body, timeout=30)
        assert r.status_code == 503, (method, path, r.status_code, r.text)
        assert r.headers["retry-after"].isdigit() and "store" in r.json()["detail"]
    r = httpx.post(b.url + "/volumes", files={"file": ("s.npy", npy_bytes(sphere_grid(20, 5)))})
    assert r.status_code == 503 and r.headers["retry-after"].isdigit()

    s3.start()
    deadline = time.monotonic() + 20
    while httpx.get(b.url + "/readyz").status_code != 200:
        assert time.monotonic() < deadline, httpx.get(b.url + "/readyz").text
        time.sleep(0.2)
    while (r := httpx.post(f"{b.url}/volumes/{ids[0]}/render", json=SCENE, timeout=60)).status_code == 503:
        assert time.monotonic() < deadline, r.text  # SeaweedFS may still say InternalError for a moment
        time.sleep(0.2)
    assert r.status_code == 200
    assert [v["id"] for v in httpx.get(b.url + "/volumes").json()] == ids


def test_replicas_started_together_store_the_demo_once(s3, tmp_path):
    reps = [replica(tmp_path, f"R{i}", s3, VOXCAST_STORE_URL=s3.url) for i in range(2)]
    for r in reps:  # both start before either is up: their start-ups overlap
        r.data_dir.mkdir(parents=True, exist_ok=True)
    try:
        import threading

        threads = [threading.Thread(target=r.start, kwargs={"timeout": 180}) for r in reps]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        lists = [httpx.get(r.url + "/volumes").json() for r in reps]
        assert lists[0] == lists[1] and len(lists[0]) == 1 and lists[0][0]["name"].startswith("demo")
    finally:
        for r in reps:
            r.stop(signal.SIGKILL)
