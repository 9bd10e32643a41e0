"""The real service in its own process, as a user starts it: demo volume, upload, restart."""

from __future__ import annotations

import httpx
import numpy as np

from bench.service import Service
from tests.conftest import npy_bytes


def test_serve_loads_demo_and_keeps_uploads_across_restart(tmp_path):
    data = tmp_path / "data"
    with Service(data) as svc:
        health = httpx.get(svc.url + "/healthz").json()
        assert health["status"] == "ok" and health["gl_renderer"]
        (demo,) = httpx.get(svc.url + "/volumes").json()
        assert demo["dims"] == [181, 217, 181]
        arr = np.arange(27, dtype=np.int16).reshape(3, 3, 3) - 13
        r = httpx.post(svc.url + "/volumes", files={"file": ("neg.npy", npy_bytes(arr))},
                       data={"name": "neg", "spacing": "[0.2, 0.2, 5]"})
        assert r.status_code == 201, r.text
        meta = r.json()
    with Service(data) as svc:  # the store is not empty now: no second demo copy
        listed = {v["id"]: v for v in httpx.get(svc.url + "/volumes").json()}
        assert set(listed) == {demo["id"], meta["id"]}
        assert listed[meta["id"]] == meta
        r = httpx.post(f"{svc.url}/volumes/{meta['id']}/probe", json={"points": [[0.4, 0.2, 10]]})
        assert r.json()["values"] == [float(arr[2, 1, 2])]
