"""Faults: a full disk, a crash mid-upload (kill -9), damaged files in the store. Nothing
acknowledged is lost."""

from __future__ import annotations

import errno
import os
import re
import signal
import socket
import time

import httpx
import numpy as np
import pytest
from fastapi.testclient import TestClient

from bench.service import Service
from server.main import create_app
from tests.conftest import npy_bytes, upload_array


def test_full_disk_during_upload_is_507_and_store_stays_consistent(settings, monkeypatch):
    with TestClient(create_app(settings)) as c:
        kept = upload_array(c, np.ones((3, 3, 3), np.uint8)).json()
        real_save = np.save

        def failing_save(f, *a, **k):
            if hasattr(f, "name") and "data.npy" in str(f.name):
                raise OSError(errno.ENOSPC, "No space left on device")
            return real_save(f, *a, **k)

        monkeypatch.setattr(np, "save", failing_save)
        r = upload_array(c, np.zeros((3, 3, 3), np.uint8))
        assert r.status_code == 507 and "disk is full" in r.json()["detail"]
        monkeypatch.setattr(np, "save", real_save)
        assert c.get("/volumes").json() == [kept]
        assert list((settings.data_dir / "tmp").iterdir()) == []
        assert upload_array(c, np.zeros((3, 3, 3), np.uint8)).status_code == 201


def test_full_disk_while_receiving_the_upload_is_507(settings, monkeypatch):
    import builtins

    import server.api.volumes as vapi

    class FullFile:
        def __init__(self, path, mode):
            self.f = builtins.open(path, mode)

        def write(self, _):
            raise OSError(errno.ENOSPC, "No space left on device")

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.f.close()

    with TestClient(create_app(settings)) as c:
        monkeypatch.setattr(vapi, "open", FullFile, raising=False)
        r = upload_array(c, np.zeros((3, 3, 3), np.uint8))
        assert r.status_code == 507 and "disk is full" in r.json()["detail"]
        assert c.get("/volumes").json() == []
    assert list((settings.data_dir / "tmp").iterdir()) == []


def test_damaged_volume_is_skipped_on_load_and_others_survive(settings):
    with TestClient(create_app(settings)) as c:
        a = upload_array(c, np.arange(27, dtype=np.uint8).reshape(3, 3, 3)).json()
        b = upload_array(c, np.ones((3, 3, 3), np.uint8)).json()
    path = settings.data_dir / "volumes" / a["id"] / "data.npy"
    raw = bytearray(path.read_bytes())
    raw[-1] ^= 0xFF  # one flipped byte: the checksum catches it
    path.write_bytes(bytes(raw))
    with TestClient(create_app(settings)) as c:
        assert [v["id"] for v in c.get("/volumes").json()] == [b["id"]]


def _slow_upload(url: str, total: int) -> None:
    """Send a multipart upload's first part and then stall, as a client mid-upload would."""
    host, port = url.removeprefix("http://").split(":")
    s = socket.create_connection((host, int(port)))
    body_head = (b'--xx\r\nContent-Disposition: form-data; name="file"; filename="big.npy"\r\n'
                 b"Content-Type: application/octet-stream\r\n\r\n")
    head = (f"POST /volumes HTTP/1.1\r\nHost: {host}\r\nContent-Type: multipart/form-data; boundary=xx\r\n"
            f"Content-Length: {total}\r\n\r\n").encode()
    s.sendall(head + body_head + npy_bytes(np.zeros((64, 64, 64), np.uint8))[: total // 4])
    return s


def test_kill_9_mid_upload_loses_nothing_acknowledged(tmp_path):
    data = tmp_path / "data"
    svc = Service(data, env={"VOXCAST_DEMO_VOLUME": "false"}).start()
    try:
        arr = np.arange(64, dtype=np.int16).reshape(4, 4, 4)
        kept = httpx.post(svc.url + "/volumes", files={"file": ("a.npy", npy_bytes(arr))}).json()
        sock = _slow_upload(svc.url, 400_000)
        time.sleep(0.5)  # the server is now receiving the body
        os.kill(svc.proc.pid, signal.SIGKILL)
        svc.proc.wait()
        sock.close()
    finally:
        svc.stop()
    with Service(data, env={"VOXCAST_DEMO_VOLUME": "false"}) as svc2:
        assert httpx.get(svc2.url + "/volumes").json() == [kept]
        v = httpx.post(f"{svc2.url}/volumes/{kept['id']}/probe",
                       json={"points": [[3, 3, 3]], "interpolation": "nearest"}).json()
        assert v["values"] == [63.0]
    assert list((data / "tmp").iterdir()) == []


@pytest.mark.parametrize("step", ["after-data", "after-meta", "before-rename"])
def test_crash_inside_store_add_leaves_no_half_volume(settings, monkeypatch, step):
    """Simulate the process dying at each point of the atomic write, then restart."""
    import server.volumes.store as store_mod

    class Crash(BaseException):
        pass

    with TestClient(create_app(settings)) as c:
        kept = upload_array(c, np.ones((2, 2, 2), np.uint8)).json()
        store = c.app.state.store

        if step == "before-rename":
            monkeypatch.setattr(store_mod.os, "rename", lambda *a: (_ for _ in ()).throw(Crash()))
        else:
            real_dump = store_mod.json.dump

            def crash_dump(*a, **k):
                if step == "after-data":
                    raise Crash()
                real_dump(*a, **k)
                raise Crash()

            monkeypatch.setattr(store_mod.json, "dump", crash_dump)
        with pytest.raises(Crash):
            store.add("doomed", np.zeros((2, 2, 2), np.uint8), store.get(kept["id"]).geometry)
        monkeypatch.undo()
    with TestClient(create_app(settings)) as c:
        assert c.get("/volumes").json() == [kept]
    assert list((settings.data_dir / "tmp").iterdir()) == []


def test_kill_9_during_renders_then_restart(tmp_path):
    import concurrent.futures as cf

    data = tmp_path / "data"
    env = {"VOXCAST_DEMO_VOLUME": "false"}
    arr = np.random.default_rng(5).integers(0, 200, (48, 48, 48), dtype=np.uint8)  # noise: nothing to skip
    scene = {"width": 192, "height": 192, "sample_distance": 0.02, "format": "npy",
             "camera": {"position": [23.5, 160, 23.5], "target": [23.5, 23.5, 23.5], "up": [0, 0, 1]},
             "transfer_function": {"color": [[0, 1, 1, 1]], "opacity": [[0, 0.001], [255, 0.002]]}}
    svc = Service(data, env=env).start()
    try:
        kept = httpx.post(svc.url + "/volumes", files={"file": ("a.npy", npy_bytes(arr))}).json()
        url = f"{svc.url}/volumes/{kept['id']}/render"
        with cf.ThreadPoolExecutor(3) as pool:
            pending = [pool.submit(httpx.post, url, json=scene, timeout=120) for _ in range(3)]
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline:  # kill once one render runs and another waits behind it
                if re.search(r"^voxcast_render_queue_depth [1-9]", httpx.get(svc.url + "/metrics").text,
                             re.M):
                    break
                time.sleep(0.02)
            os.kill(svc.proc.pid, signal.SIGKILL)
            svc.proc.wait()
            interrupted = 0
            for f in pending:
                try:
                    f.result()
                except httpx.HTTPError:
                    interrupted += 1
        assert interrupted >= 1  # the kill did land while renders were under way
    finally:
        svc.stop()
    with Service(data, env=env) as svc2:
        assert httpx.get(svc2.url + "/volumes").json() == [kept]
        r = httpx.post(f"{svc2.url}/volumes/{kept['id']}/render", json={**scene, "sample_distance": 1.0})
        assert r.status_code == 200
        assert httpx.get(svc2.url + "/healthz").json()["status"] == "ok"
