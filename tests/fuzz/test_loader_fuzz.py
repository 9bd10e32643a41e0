"""Every file loader, fed arbitrary and truncated bytes: a 4xx with a message, never a 5xx or a hang."""

from __future__ import annotations

import gzip

import nibabel as nib
import numpy as np
import pytest
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from server.config import Settings
from server.main import create_app
from server.volumes.readers import supported_suffixes
from tests.conftest import npy_bytes


@pytest.fixture(scope="module")
def fuzz_client(tmp_path_factory):
    s = Settings(data_dir=tmp_path_factory.mktemp("loaders"), demo_volume=False, max_volume_bytes=1 << 24)
    with TestClient(create_app(s)) as c:
        yield c


def _nifti_bytes() -> bytes:
    img = nib.Nifti1Image(np.arange(60, dtype=np.int16).reshape(5, 4, 3), np.diag([2.0, 2.0, 3.0, 1.0]))
    return gzip.compress(img.to_bytes())


def _nrrd_bytes(tmp_path) -> bytes:
    import nrrd

    path = tmp_path / "v.nrrd"
    nrrd.write(str(path), np.arange(60, dtype=np.uint16).reshape(3, 4, 5),
               {"space": "left-posterior-superior",
               "space directions": np.eye(3), "space origin": [1.0, 2.0, 3.0], "encoding": "gzip"})
    return path.read_bytes()


def _assert_clean_refusal_or_success(client, filename: str, payload: bytes) -> None:
    r = client.post("/volumes", files={"file": (filename, payload)})
    assert r.status_code < 500, (filename, r.status_code, r.text)
    assert isinstance(r.json()["detail"] if r.status_code >= 400 else r.json()["id"], str)
    if r.status_code == 201:
        client.delete(f"/volumes/{r.json()['id']}")


@settings(max_examples=15, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(payload=st.binary(max_size=2048))
def test_arbitrary_bytes_for_every_format(fuzz_client, payload):
    for suffix in supported_suffixes():
        _assert_clean_refusal_or_success(fuzz_client, "fuzz" + suffix, payload)


@pytest.mark.parametrize("fmt", ["npy", "nii.gz", "nii", "nrrd"])
def test_every_truncation_point_is_refused_cleanly(fuzz_client, tmp_path, fmt):
    whole = {
        "npy": lambda: npy_bytes(np.arange(120, dtype=np.float32).reshape(4, 5, 6)),
        "nii.gz": _nifti_bytes,
        "nii": lambda: gzip.decompress(_nifti_bytes()),
        "nrrd": lambda: _nrrd_bytes(tmp_path),
    }[fmt]()
    cuts = sorted(set(np.linspace(0, len(whole) - 1, 40).astype(int).tolist()))
    for cut in cuts:
        _assert_clean_refusal_or_success(fuzz_client, "cut." + fmt, whole[:cut])
    r = fuzz_client.post("/volumes", files={"file": ("whole." + fmt, whole)})
    assert r.status_code == 201, r.text


@settings(max_examples=25, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_mutated_npy_headers(fuzz_client, data):
    whole = bytearray(npy_bytes(np.arange(24, dtype=np.int16).reshape(2, 3, 4)))
    for _ in range(data.draw(st.integers(1, 4))):
        pos = data.draw(st.integers(0, 127))
        whole[pos] = data.draw(st.integers(0, 255))
    _assert_clean_refusal_or_success(fuzz_client, "mut.npy", bytes(whole))
