"""The render service (server/render/service.py) as the API uses it: /metrics and /healthz read a snapshot
the GL thread made, so they answer while the GL thread is busy and never iterate its live dictionaries
(the old "OrderedDict mutated during iteration" under load); a slow plan runs off the event loop."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from fastapi.testclient import TestClient

from server.config import Settings
from server.main import create_app
from server.render import service as service_module
from server.render.centre import tile_origin
from tests.conftest import gauge, upload_array

pytestmark = pytest.mark.gl

N = 24
CAM = {"position": [11.5, 11.5, 80], "target": [11.5, 11.5, 11.5], "up": [0, 1, 0], "fov_deg": 30}


def tf(k: int) -> dict:
    return {"color": [[0, 0.9, 0.5, 0.2], [255, 0.1 + 0.01 * k, 0.5, 1]], "opacity": [[0, 0], [40 + k, 0.3]]}


def body(k: int = 0, **kw) -> dict:
    return {"width": 24, "height": 24, "camera": CAM, "transfer_function": tf(k), **kw}


@pytest.fixture
def client(tmp_path):
    # room for about two of the volumes below with their brick grids: renders of three evict all the time
    settings = Settings(data_dir=tmp_path / "d", demo_volume=False, gpu_budget_bytes=2 * N**3 + 4096)
    with TestClient(create_app(settings)) as c:
        yield c


def answered_within(fn, seconds: float):
    """fn() on another thread; its result, or AssertionError when it has not answered in time."""
    out: list = []
    th = threading.Thread(target=lambda: out.append(fn()), daemon=True)
    th.start()
    th.join(seconds)
    assert out, f"no answer within {seconds} s"
    return out[0]


def test_metrics_and_healthz_answer_while_the_gl_thread_is_busy(client):
    vid = upload_array(client, np.full((N, N, N), 90, np.uint8)).json()["id"]
    assert client.post(f"/volumes/{vid}/render", json=body()).status_code == 200
    service = client.app.state.render
    gate = threading.Event()
    blocker = service.gl.submit(lambda ctx: gate.wait(30))  # the GL thread is now busy
    try:
        metrics = answered_within(lambda: client.get("/metrics"), 10)
        health = answered_within(lambda: client.get("/healthz"), 10)
    finally:
        gate.set()
    assert blocker.result(30) is True
    assert metrics.status_code == 200 and health.status_code == 200
    assert health.json()["status"] == "ok"
    snapshot = service._snapshot
    assert snapshot.resident_volumes == (vid,) and snapshot.gpu_bytes > N**3
    assert gauge(metrics.text, "voxcast_gpu_texture_bytes") == snapshot.gpu_bytes
    assert gauge(metrics.text, "voxcast_gpu_volumes_resident") == 1


def gl_thread_only(monkeypatch):
    """Make the renderer's caches refuse to be read off the GL thread (what the old /metrics did)."""
    from server.render.renderer import Renderer
    from server.render.textures import TextureCache

    for cls, name in ((TextureCache, "bytes_used"), (Renderer, "gpu_bytes")):
        real = getattr(cls, name)

        def checked(self, real=real, name=name):
            assert threading.current_thread().name == "voxcast-gl", (
                f"{name} read on {threading.current_thread().name}")
            return real.fget(self)

        monkeypatch.setattr(cls, name, property(checked))


def test_metrics_hammered_while_renders_evict_and_add_textures(client, monkeypatch):
    gl_thread_only(monkeypatch)
    rng = np.random.default_rng(1)
    ids = [upload_array(client, rng.integers(0, 255, (N, N, N), dtype=np.uint8)).json()["id"]
           for _ in range(3)]
    errors: list = []
    done = threading.Event()

    def renders(worker: int) -> None:
        try:
            for k in range(12):  # another volume and another TF each time: textures come and go
                r = client.post(f"/volumes/{ids[(worker + k) % 3]}/render",
                                json=body(worker * 20 + k, shading={} if k % 2 else None))
                if r.status_code not in (200, 503):  # 503: the queue was full, a fair answer
                    errors.append(r.text)
        except Exception as exc:  # noqa: BLE001 - reported below
            errors.append(repr(exc))

    def scrape(answers: list) -> None:
        while not done.is_set():
            r = client.get("/metrics")
            answers.append((r.status_code, gauge(r.text, "voxcast_gpu_texture_bytes")))

    answers: list = []
    scraper = threading.Thread(target=scrape, args=(answers,))
    workers = [threading.Thread(target=renders, args=(w,)) for w in range(3)]
    scraper.start()
    for w in workers:
        w.start()
    for w in workers:
        w.join(300)
    done.set()
    scraper.join(30)
    assert errors == []
    assert len(answers) >= 10 and all(status == 200 for status, _ in answers)
    budget = client.app.state.settings.gpu_budget_bytes
    # on top of volumes: the TF tables kept, the frame buffers, and on llvmpipe the frame's tile-centred
    # target (server/render/centre.py: the 24x24 frame drawn at an offset in a larger texture)
    centred = (24 + tile_origin(24)) ** 2 * 16
    tables = 16 * 8192 * 16 + 2 * 24 * 24 * 16 + centred
    assert all(0 <= b <= budget + tables for _, b in answers), max(b for _, b in answers)
    assert any(b > 0 for _, b in answers)
    final = gauge(client.get("/metrics").text, "voxcast_gpu_texture_bytes")
    assert final == client.app.state.render._snapshot.gpu_bytes


def test_a_slow_plan_does_not_delay_healthz(client, monkeypatch):
    vid = upload_array(client, np.full((N, N, N), 90, np.uint8)).json()["id"]
    started, release = threading.Event(), threading.Event()
    real = service_module.build_plan

    def slow_plan(*args):
        started.set()
        release.wait(30)  # as slow as it takes the test to ask /healthz
        return real(*args)

    monkeypatch.setattr(service_module, "build_plan", slow_plan)
    result: list = []
    render = threading.Thread(target=lambda: result.append(client.post(f"/volumes/{vid}/render",
                                                                       json=body())))
    render.start()
    try:
        assert started.wait(10)
        t = time.perf_counter()
        health = answered_within(lambda: client.get("/healthz"), 10)  # a plan on the loop would block it
        assert health.status_code == 200 and not release.is_set() and time.perf_counter() - t < 10
    finally:
        release.set()
    render.join(60)
    assert result and result[0].status_code == 200


def test_delete_drops_the_volume_from_the_snapshot(client):
    vid = upload_array(client, np.full((N, N, N), 90, np.uint8)).json()["id"]
    assert client.post(f"/volumes/{vid}/render", json=body()).status_code == 200
    assert gauge(client.get("/metrics").text, "voxcast_gpu_volumes_resident") == 1
    assert client.delete(f"/volumes/{vid}").status_code == 204
    client.app.state.render.gl.call(lambda ctx: None, timeout=30)  # the release job has run
    assert gauge(client.get("/metrics").text, "voxcast_gpu_volumes_resident") == 0
