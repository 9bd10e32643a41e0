"""Shared fixtures: a service on a temporary data directory, and helpers to upload arrays."""

from __future__ import annotations

import io
import json
import re
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient

from server.config import Settings
from server.main import create_app

# the real MRI every test may use: the embedded demo head (Colin27 T1 'ch2', 181 x 217 x 181 uint8, 1 mm)
CH2 = Path(__file__).resolve().parents[1] / "server" / "demo" / "ch2.nii.gz"


@pytest.fixture
def settings(tmp_path) -> Settings:
    return Settings(data_dir=tmp_path / "data", demo_volume=False)


@pytest.fixture
def client(settings):
    with TestClient(create_app(settings)) as c:
        yield c


def npy_bytes(arr: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, arr, allow_pickle=False)
    return buf.getvalue()


def gauge(text: str, name: str) -> float:
    """An unlabelled gauge's value in a /metrics text (Prometheus format)."""
    m = re.search(rf"^{name} (\S+)$", text, re.M)
    assert m, f"{name} missing from /metrics"
    return float(m.group(1))


def upload_array(client, arr: np.ndarray, filename: str = "vol.npy", **fields):
    """POST an array as .npy; geometry fields (lists) are sent as JSON, others as text."""
    data = {k: (json.dumps(v) if isinstance(v, (list, tuple)) else str(v)) for k, v in fields.items()}
    return client.post("/volumes", files={"file": (filename, npy_bytes(arr))}, data=data)


def upload_file(client, path: Path, filename: str | None = None, **fields):
    data = {k: (json.dumps(v) if isinstance(v, (list, tuple)) else str(v)) for k, v in fields.items()}
    with open(path, "rb") as f:
        return client.post("/volumes", files={"file": (filename or path.name, f)}, data=data)


def sphere_grid(n: int = 100, radius: float = 40.0, value: int = 255) -> np.ndarray:
    """The classic exercise: an n^3 uint8 grid with a sphere of `value` around the centre (n/2, n/2, n/2)."""
    k, j, i = np.mgrid[0:n, 0:n, 0:n]
    c = n / 2
    inside = (i - c) ** 2 + (j - c) ** 2 + (k - c) ** 2 <= radius**2
    return np.where(inside, value, 0).astype(np.uint8)
