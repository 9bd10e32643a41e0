"""Client-test fixtures: one real `voxcast serve` process for the package, as a user would run it.

The service asks for a token (so every client call sends one), keeps a render queue of 1 (so a few
concurrent renders are enough to meet 503s) and caps stored volumes at 4 MiB (so a 413 is cheap).
"""

from __future__ import annotations

import httpx
import numpy as np
import pytest

from bench.service import Service

TOKEN = "client-test-token"
MAX_VOLUME_BYTES = 4 << 20


@pytest.fixture(scope="package")
def service(tmp_path_factory):
    env = {
        "VOXCAST_DEMO_VOLUME": "false",
        "VOXCAST_TOKEN": TOKEN,
        "VOXCAST_RENDER_QUEUE_SIZE": "1",
        "VOXCAST_MAX_VOLUME_BYTES": str(MAX_VOLUME_BYTES),
    }
    svc = Service(tmp_path_factory.mktemp("client") / "data", env=env).start()
    try:
        assert httpx.get(svc.url + "/healthz", timeout=5.0).json()["status"] == "ok"
        yield svc
    finally:
        svc.stop()


@pytest.fixture
def client(service):
    from voxcast.client import Client

    with Client(service.url, token=TOKEN) as c:
        yield c


def ball(n: int = 24) -> np.ndarray:
    """A uint8 ball of 200 in a cube of 20, radius n/3 around the centre: shapes that a turn changes."""
    k, j, i = np.mgrid[0:n, 0:n, 0:n]
    c = (n - 1) / 2
    inside = (i - c) ** 2 + ((j - c) * 1.5) ** 2 + (k - c) ** 2 <= (n / 3) ** 2
    return np.where(inside, 200, 20).astype(np.uint8)
