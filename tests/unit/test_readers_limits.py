"""Bounded reading: size claims refused before allocation, truncation reported, zip archives kept in check."""

from __future__ import annotations

import gzip
import time
import tracemalloc
import zlib

import numpy as np
import pytest

from server.volumes import archive
from server.volumes.readers import read_volume
from tests.unit.test_readers_fixtures import asymmetric_volume, dicom_series, png_bytes, zip_bytes

HUGE = "[100000, 100000, 100000]"


def status_of(path, fields=None, max_bytes=1 << 20, name=None):
    with pytest.raises(Exception) as err:
        read_volume(path, name or path.name, fields or {}, max_bytes)
    return err.value.status, err.value.message


def test_headers_claiming_too_much_are_413_before_reading(tmp_path):
    (tmp_path / "a.mha").write_bytes(
        b"NDims = 3\nDimSize = 100000 100000 100000\nElementType = MET_FLOAT\nElementDataFile = LOCAL\n"
    )
    (tmp_path / "a.nrrd").write_bytes(
        b"NRRD0004\ntype: float\ndimension: 3\nsizes: 100000 100000 100000\nencoding: gzip\n\n"
    )
    (tmp_path / "a.raw").write_bytes(b"\0" * 16)
    hdr = bytearray(gzip.decompress(_tiny_nifti(tmp_path)))
    np.frombuffer(hdr, dtype="<i2", count=8, offset=40)  # dim[0..7]
    hdr[42:48] = np.array([30000, 30000, 30000], "<i2").tobytes()
    (tmp_path / "a.nii.gz").write_bytes(gzip.compress(bytes(hdr)))
    start = time.perf_counter()
    for name, fields in [
        ("a.mha", {}),
        ("a.nrrd", {}),
        ("a.raw", {"dims": HUGE, "dtype": "uint8"}),
        ("a.nii.gz", {}),
    ]:
        status, message = status_of(tmp_path / name, fields)
        assert status == 413, (name, message)
        assert "limit" in message
    assert time.perf_counter() - start < 2  # nothing of the claimed size was allocated or read


def _tiny_nifti(tmp_path) -> bytes:
    import nibabel as nib

    nib.save(nib.Nifti1Image(np.zeros((2, 2, 2), np.uint8), np.eye(4)), str(tmp_path / "t.nii.gz"))
    return (tmp_path / "t.nii.gz").read_bytes()


def test_stacks_and_series_are_checked_against_the_limit(tmp_path):
    vol = asymmetric_volume((4, 32, 32), np.int16)
    (tmp_path / "d.zip").write_bytes(zip_bytes(dicom_series(vol)))
    assert status_of(tmp_path / "d.zip", max_bytes=4 * 32 * 32)[0] == 413
    (tmp_path / "p.zip").write_bytes(
        zip_bytes({f"{k}.png": png_bytes(vol[k].astype(np.uint8)) for k in range(4)})
    )
    assert status_of(tmp_path / "p.zip", max_bytes=2000)[0] == 413
    import tifffile

    tifffile.imwrite(tmp_path / "t.tif", vol, photometric="minisblack")
    assert status_of(tmp_path / "t.tif", max_bytes=2000)[0] == 413


def test_compressed_data_is_inflated_only_as_far_as_claimed(tmp_path):
    bomb = zlib.compress(b"\0" * (64 << 20), 9)  # 64 MiB of zeros in ~64 kB
    head = (b"NDims = 3\nDimSize = 4 4 4\nElementType = MET_UCHAR\nCompressedData = True\n"
            b"ElementDataFile = LOCAL\n")
    (tmp_path / "b.mha").write_bytes(head + bomb)
    nrrd = b"NRRD0004\ntype: uint8\ndimension: 3\nsizes: 4 4 4\nencoding: gzip\n\n" + gzip.compress(
        b"\0" * (64 << 20)
    )
    (tmp_path / "b.nrrd").write_bytes(nrrd)
    tracemalloc.start()
    try:
        loaded = read_volume(tmp_path / "b.mha", "b.mha", {}, 1 << 20)
        assert read_volume(tmp_path / "b.nrrd", "b.nrrd", {}, 1 << 20).data.shape == (4, 4, 4)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert loaded.data.shape == (4, 4, 4) and not loaded.data.any()
    assert peak < 8 << 20  # inflating the whole stream would hold 64 MiB


def test_zip_bomb_ratio_is_400(tmp_path):
    (tmp_path / "z.zip").write_bytes(zip_bytes({"a.raw": b"\0" * (16 << 20)}))
    status, message = status_of(tmp_path / "z.zip", max_bytes=1 << 30)
    assert status == 400 and "zip bomb" in message


def test_zip_total_and_entry_limits(tmp_path, monkeypatch):
    monkeypatch.setattr(archive, "HEADER_ALLOWANCE", 0)
    rng = np.random.default_rng(0)
    members = {f"{k}.png": rng.integers(0, 255, 3000, dtype=np.uint8).tobytes() for k in range(4)}
    (tmp_path / "big.zip").write_bytes(zip_bytes(members))
    status, message = status_of(tmp_path / "big.zip", max_bytes=2000)  # 12000 bytes > 4 x 2000
    assert status == 413 and "unpacks to 12000 bytes" in message
    monkeypatch.setattr(archive, "MAX_ENTRIES", 3)
    status, message = status_of(tmp_path / "big.zip", max_bytes=1 << 30)
    assert status == 400 and "4 entries" in message


def test_zip_names_are_never_paths(tmp_path):
    secret = tmp_path / "secret.raw"
    secret.write_bytes(b"\7" * 8)
    head = b"NDims = 3\nDimSize = 2 2 2\nElementType = MET_UCHAR\nElementDataFile = ../../secret.raw\n"
    (tmp_path / "up").mkdir()
    (tmp_path / "up" / "e.zip").write_bytes(zip_bytes({"a/b/e.mhd": head}))
    status, message = status_of(tmp_path / "up" / "e.zip")
    assert status == 400 and "not in the archive" in message
    # a traversal name inside the archive is matched as a label, read from the archive, written nowhere
    (tmp_path / "up" / "f.zip").write_bytes(
        zip_bytes({"../../x.mhd": head.replace(b"../../secret", b"x"), "x.raw": b"\1" * 8})
    )
    loaded = read_volume(tmp_path / "up" / "f.zip", "f.zip", {}, 1 << 20)
    assert (loaded.data == 1).all()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["secret.raw", "up"]


def test_damaged_zip_is_400(tmp_path):
    (tmp_path / "x.zip").write_bytes(b"PK\3\4 not really")
    assert status_of(tmp_path / "x.zip")[0] == 400
    good = zip_bytes(
        {"a.png": png_bytes(np.zeros((4, 4), np.uint8)), "b.png": png_bytes(np.zeros((4, 4), np.uint8))}
    )
    (tmp_path / "y.zip").write_bytes(good[:-30])
    assert status_of(tmp_path / "y.zip")[0] == 400
