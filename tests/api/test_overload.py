"""Under overload the bounded render queue sheds load (503 + Retry-After); a client that leaves while
its render waits costs no GL work. Against a real process, since disconnects need a real socket."""

from __future__ import annotations

import concurrent.futures as cf
import json
import socket
import time

import httpx
import numpy as np
import pytest

from bench.service import Service
from tests.conftest import gauge, npy_bytes

SLOW = {  # ~1-2 s on llvmpipe: a 256x256 composite at a small step through 64^3 noise (nothing to skip)
    "width": 256, "height": 256,
    "camera": {"position": [31.5, 200, 31.5], "target": [31.5, 31.5, 31.5], "up": [0, 0, 1], "fov_deg": 25},
    "transfer_function": {"color": [[0, 1, 1, 1]], "opacity": [[0, 0.0005], [255, 0.001]]},
    "sample_distance": 0.02, "format": "npy",
}


@pytest.fixture(scope="module")
def busy_service(tmp_path_factory):
    env = {"VOXCAST_DEMO_VOLUME": "false", "VOXCAST_RENDER_QUEUE_SIZE": "1"}
    svc = Service(tmp_path_factory.mktemp("overload") / "data", env=env).start()
    arr = np.random.default_rng(3).integers(0, 255, (64, 64, 64), dtype=np.uint8)
    svc.vid = httpx.post(svc.url + "/volumes", files={"file": ("n.npy", npy_bytes(arr))}).json()["id"]
    yield svc
    svc.stop()


def _renders_done(svc) -> float:
    text = httpx.get(svc.url + "/metrics").text
    return sum(float(line.split()[-1]) for line in text.splitlines()
               if line.startswith("voxcast_renders_total{"))


def test_overload_answers_503_with_retry_after(busy_service):
    url = f"{busy_service.url}/volumes/{busy_service.vid}/render"
    with cf.ThreadPoolExecutor(8) as pool:
        answers = list(pool.map(lambda _: httpx.post(url, json=SLOW, timeout=120), range(8)))
    codes = sorted(r.status_code for r in answers)
    assert 200 in codes and 503 in codes, codes
    assert set(codes) <= {200, 503}
    for r in answers:
        if r.status_code == 503:
            assert r.headers["retry-after"] == "1" and "busy" in r.json()["detail"]
    assert httpx.get(busy_service.url + "/healthz").json()["status"] == "ok"


def _wait_for(svc, name: str, value: float, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while gauge(httpx.get(svc.url + "/metrics").text, name) != value:
        assert time.monotonic() < deadline, f"{name} never reached {value}"
        time.sleep(0.02)


def test_a_client_that_disconnects_has_its_queued_render_dropped(busy_service):
    url = f"{busy_service.url}/volumes/{busy_service.vid}/render"
    before = _renders_done(busy_service)
    with cf.ThreadPoolExecutor(1) as pool:
        running = pool.submit(httpx.post, url, json=SLOW, timeout=120)  # occupies the GL thread
        # on the GL thread now (a fixed sleep raced a loaded machine: the second request could go first)
        _wait_for(busy_service, "voxcast_render_drawing", 1)
        body = json.dumps(SLOW).encode()
        s = socket.create_connection(("127.0.0.1", busy_service.port))
        s.sendall(f"POST /volumes/{busy_service.vid}/render HTTP/1.1\r\nHost: x\r\n"
                  f"Content-Type: application/json\r\nContent-Length: {len(body)}\r\n\r\n".encode() + body)
        _wait_for(busy_service, "voxcast_render_queue_depth", 1)  # queued behind the running one now
        assert not running.done()
        s.close()  # ... and its client leaves
        assert running.result().status_code == 200
    time.sleep(1.0)
    # only the render whose client stayed was drawn
    assert _renders_done(busy_service) - before == 1
