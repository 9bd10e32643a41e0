"""Uploads of several files (a DICOM folder), DICOM recognised by content, and a full disk while spooling."""

from __future__ import annotations

import errno
import io
from tempfile import SpooledTemporaryFile

import numpy as np
import pytest
from PIL import Image

from tests.conftest import npy_bytes
from tests.unit.test_readers_fixtures import asymmetric_volume, dicom_series, dicom_slice, zip_bytes

ORIENTATION = (1, 0, 0, 0, 0, -1)  # a coronal series: rows run down the patient


def scanner_names(files: dict[str, bytes]) -> list[tuple[str, bytes]]:
    """The series under the names scanners and PACS exports write: UIDs (whose 'extension' is a number),
    bare names, a few .dcm, and some files without the 128-byte preamble."""
    out = []
    for n, data in enumerate(files.values()):
        name = (f"1.2.840.113619.2.55.3.{1000 + n}", f"IM_{n:04d}", f"slice{n}.dcm")[n % 3]
        out.append((name, data[132:] if n % 2 == 1 else data))  # no preamble and no 'DICM' mark
    return out


def post_files(client, parts: list[tuple[str, bytes]], **data):
    return client.post("/volumes", files=[("file", (name, body)) for name, body in parts], data=data)


def slice_png(client, vid: str) -> np.ndarray:
    r = client.get(f"/volumes/{vid}/slice", params={"axis": "k", "index": 2})
    return np.asarray(Image.open(io.BytesIO(r.content)))


def test_a_folder_of_dicom_files_is_one_series(client):
    vol = asymmetric_volume((5, 6, 7), np.int16)
    files = dicom_series(vol, orientation=ORIENTATION, dz=1.5)
    parts = scanner_names(files) + [("README.txt", b"exported by a PACS"),
                                    ("Thumbs.db", b"\x00\x01junk" * 40)]
    r = post_files(client, parts)
    assert r.status_code == 201, r.text
    meta = r.json()
    # the same series as a .zip: the same volume
    zipped = client.post("/volumes", files={"file": ("series.zip", zip_bytes(files))}).json()
    for key in ("dims", "dtype", "spacing", "origin", "direction", "range"):
        assert meta[key] == zipped[key], key
    assert meta["dims"] == [7, 6, 5] and meta["name"] == "test series"
    assert np.array_equal(slice_png(client, meta["id"]), slice_png(client, zipped["id"]))


def test_more_than_a_thousand_files(client):
    """Starlette parses at most 1000 files per form by default; a thin-slice CT has more."""
    vol = np.arange(1200 * 4, dtype=np.uint16).reshape(1200, 2, 2)
    files = dicom_series(vol, dz=0.5, shuffle=False)
    r = post_files(client, [(f"IM{n}", data) for n, data in enumerate(files.values())])
    assert r.status_code == 201, r.text
    assert r.json()["dims"] == [2, 2, 1200]


def test_a_single_extensionless_dicom_file(client):
    import pydicom
    from pydicom.dataset import Dataset
    from pydicom.sequence import Sequence

    vol = asymmetric_volume((4, 5, 6), np.uint16)
    ds = pydicom.dcmread(io.BytesIO(dicom_slice(vol[0], (0, 0, 0), (1, 0, 0, 0, 1, 0))))
    for key in ("ImagePositionPatient", "ImageOrientationPatient", "PixelSpacing"):
        del ds[key]
    ds.NumberOfFrames = 4
    ds.PixelData = vol.tobytes()
    shared = Dataset()
    shared.PlaneOrientationSequence = Sequence([Dataset()])
    shared.PlaneOrientationSequence[0].ImageOrientationPatient = [1, 0, 0, 0, 1, 0]
    shared.PixelMeasuresSequence = Sequence([Dataset()])
    shared.PixelMeasuresSequence[0].PixelSpacing = [0.5, 0.5]
    ds.SharedFunctionalGroupsSequence = Sequence([shared])
    per = []
    for k in range(4):
        f = Dataset()
        f.PlanePositionSequence = Sequence([Dataset()])
        f.PlanePositionSequence[0].ImagePositionPatient = [0, 0, 2.0 * k]
        per.append(f)
    ds.PerFrameFunctionalGroupsSequence = Sequence(per)
    buf = io.BytesIO()
    ds.save_as(buf, enforce_file_format=True)
    r = post_files(client, [("ENHANCED0001", buf.getvalue())])
    assert r.status_code == 201, r.text
    assert r.json()["dims"] == [6, 5, 4] and r.json()["spacing"] == pytest.approx([0.5, 0.5, 2.0])
    # one slice alone: recognised as DICOM (not 415), refused because a volume needs two
    one = post_files(client, [("IM0001", dicom_slice(vol[0], (0, 0, 0), (1, 0, 0, 0, 1, 0)))])
    assert one.status_code == 422 and "single image" in one.json()["detail"]


def test_files_that_are_not_dicom(client):
    r = post_files(client, [("notes", b"just some text, no extension")])
    assert r.status_code == 415 and "'notes'" in r.json()["detail"] and "DICOM" in r.json()["detail"]
    r = post_files(client, [("a.npy", npy_bytes(np.zeros((2, 2, 2), np.uint8))), ("b", b"\x00" * 300)])
    assert r.status_code == 400 and "no DICOM images" in r.json()["detail"]
    assert client.get("/volumes").json() == []


def test_disk_full_while_the_body_is_spooled_is_507(client, settings, monkeypatch):
    """The multipart parser spools each file part to a temporary file before the endpoint runs; a full disk
    there (injected on the spooling file's writes) is a 507 like the later stages, and nothing is stored."""
    import starlette.formparsers

    class FullDisk(SpooledTemporaryFile):
        def write(self, s):
            if self.tell() + len(s) > 256 << 10:
                raise OSError(errno.ENOSPC, "No space left on device")
            return super().write(s)

    monkeypatch.setattr(starlette.formparsers, "SpooledTemporaryFile", FullDisk)
    big = npy_bytes(np.zeros((64, 64, 128), np.uint8))  # 512 KiB
    r = client.post("/volumes", files={"file": ("big.npy", big)})
    assert r.status_code == 507, r.text
    assert "disk is full" in r.json()["detail"]
    assert client.get("/volumes").json() == []
    assert list((settings.data_dir / "tmp").iterdir()) == []
    # a small body that fits the spool still goes through
    r = client.post("/volumes", files={"file": ("small.npy", npy_bytes(np.zeros((8, 8, 8), np.uint8)))})
    assert r.status_code == 201


def test_a_dynamic_dicom_folder_is_4d(client):
    import pydicom

    vols = [asymmetric_volume((3, 4, 5), np.uint16, seed=t) for t in range(2)]
    parts = []
    for t, vol in enumerate(vols):
        for n, data in enumerate(dicom_series(vol, dz=2.0, orientation=(1, 0, 0, 0, 1, 0)).values()):
            ds = pydicom.dcmread(io.BytesIO(data))
            ds.TemporalPositionIdentifier, ds.TriggerTime = t + 1, f"{1500 * t}"
            buf = io.BytesIO()
            ds.save_as(buf, enforce_file_format=True)
            parts.append((f"IM_{t}_{n}", buf.getvalue()))
    r = post_files(client, parts[::-1])
    assert r.status_code == 201, r.text
    meta = r.json()
    assert meta["frames"] == 2 and meta["frame_interval_s"] == pytest.approx(1.5)
    assert meta["dims"] == [5, 4, 3]
    # sample (i, j, k) = (4, 3, 2) of frame 1: LPS (10 + 4 * 0.6, -20 + 3 * 0.8, 30 + 2 * 2) -> RAS
    point = [-(10 + 4 * 0.6), -(-20 + 3 * 0.8), 30 + 2 * 2.0]
    got = client.post(f"/volumes/{meta['id']}/probe",
                      json={"points": [point], "frame": 1, "interpolation": "nearest"})
    assert got.json()["values"] == [float(vols[1][2, 3, 4])]
