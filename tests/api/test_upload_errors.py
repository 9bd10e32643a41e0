"""Damaged uploads of every format: a 4xx naming the user's file, never a server path; MetaImage advice
that works (a header with its data file in a .zip, or as two file parts)."""

from __future__ import annotations

import gzip
import io

import nibabel as nib
import numpy as np
import pytest
import tifffile

from tests.conftest import npy_bytes
from tests.unit.test_readers_fixtures import asymmetric_volume, dicom_series, png_bytes, zip_bytes

VOL = asymmetric_volume((4, 5, 6), np.int16)  # (nz, ny, nx)
MHD = ("ObjectType = Image\nNDims = 3\nDimSize = 6 5 4\nElementType = MET_SHORT\nElementSpacing = 1 1 2\n"
       "Offset = 0 0 0\nElementDataFile = {}\n")  # fmt: skip


def nifti_bytes(gz: bool) -> bytes:
    img = nib.Nifti1Image(VOL.transpose(2, 1, 0), np.diag([1.0, 1.0, 2.0, 1.0]))
    raw = img.to_bytes()
    return gzip.compress(raw) if gz else raw


def nrrd_bytes() -> bytes:
    head = "NRRD0004\ntype: short\ndimension: 3\nsizes: 6 5 4\nendian: little\nencoding: gzip\n\n"
    return head.encode() + gzip.compress(VOL.astype("<i2").tobytes())


def tiff_bytes() -> bytes:
    buf = io.BytesIO()
    tifffile.imwrite(buf, VOL, photometric="minisblack")
    return buf.getvalue()


# the user's names: spaces and capitals, so a match is not an accident
UPLOADS = {
    "My Scan.npy": (lambda: npy_bytes(VOL), {}),
    "My Scan.nii": (lambda: nifti_bytes(False), {}),
    "My Scan.nii.gz": (lambda: nifti_bytes(True), {}),
    "My Scan.nrrd": (nrrd_bytes, {}),
    "My Scan.mha": (lambda: MHD.format("LOCAL").encode() + VOL.astype("<i2").tobytes(), {}),
    "My Scan.tif": (tiff_bytes, {}),
    "My Scan.raw": (lambda: VOL.astype("<i2").tobytes(), {"dims": "[6, 5, 4]", "dtype": "int16"}),
    "My Series.zip": (lambda: zip_bytes(dicom_series(VOL.astype(np.uint16))), {}),
    "My Slices.zip": (lambda: zip_bytes({f"s{k}.png": png_bytes(VOL[k].astype(np.uint8)) for k in range(4)}),
                      {}),
    "My Header.zip": (lambda: zip_bytes({"h.mhd": MHD.format("h.raw").encode(),
                                         "h.raw": VOL.astype("<i2").tobytes()}), {}),
    "My Scan.dcm": (lambda: next(iter(dicom_series(VOL.astype(np.uint16)).values())), {}),
    "My Scan.seg.nrrd": (nrrd_bytes, {}),
}


def damaged(data: bytes) -> dict[str, bytes]:
    mid = len(data) // 2
    flipped = bytearray(data)
    for k in range(0, min(len(data), 400), 7):  # the header region: every 7th byte inverted
        flipped[k] ^= 0xFF
    return {"empty": b"", "10 bytes": data[:10], "half": data[:mid], "all but 1 byte": data[:-1],
            "flipped header": bytes(flipped), "garbage": bytes(range(256)) * 8}  # fmt: skip


def server_paths(settings) -> list[str]:
    root = settings.data_dir.resolve()
    return [str(root), str(settings.data_dir), "/tmp/", "upload-", "part-0", "tmp/"]


@pytest.mark.parametrize("filename", list(UPLOADS))
def test_damaged_files_name_the_file_and_no_server_path(client, settings, filename):
    make, fields = UPLOADS[filename]
    good = make()
    r = client.post("/volumes", files={"file": (filename, good)}, data=fields)
    # the undamaged file loads (a lone DICOM slice is refused: a volume needs two)
    assert r.status_code == (422 if filename.endswith(".dcm") else 201), r.text
    for how, data in damaged(good).items():
        r = client.post("/volumes", files={"file": (filename, data)}, data=fields)
        if r.status_code == 201:  # damage that leaves a readable file (bytes of data flipped)
            continue
        assert 400 <= r.status_code < 500, (how, r.status_code, r.text)
        detail = r.json()["detail"]
        assert filename in detail, (how, detail)
        for p in server_paths(settings):
            assert p not in detail, (how, p, detail)


def test_unknown_extension_names_the_file(client, settings):
    r = client.post("/volumes", files={"file": ("notes.docx", b"PK\x03\x04 not a volume")})
    assert r.status_code == 415 and "notes.docx" in r.json()["detail"]


# -- MetaImage: the advice for a lone header holds ----------------------------------------------------------
def test_lone_metaimage_header_advice_works(client):
    header = MHD.format("scan.raw").encode()
    data = VOL.astype("<i2").tobytes()
    for lone in ("scan.mhd", "scan.mha"):
        r = client.post("/volumes", files={"file": (lone, header)})
        assert r.status_code == 400
        detail = r.json()["detail"]
        assert "together" in detail and ".zip" in detail and "scan.raw" in detail
        # as it says: one .zip holding both (an ITK .mha header may name a data file too)
        r = client.post("/volumes", files={"file": ("scan.zip", zip_bytes({lone: header, "scan.raw": data}))})
        assert r.status_code == 201, r.text
        assert r.json()["dims"] == [6, 5, 4] and r.json()["spacing"] == [1, 1, 2]
        # MetaImage is LPS: sample (5, 4, 3) lies at RAS (-5, -4, 6)
        probe = client.post(f"/volumes/{r.json()['id']}/probe", json={"points": [[-5, -4, 6]],
                                                                       "interpolation": "nearest"})
        assert probe.json()["values"] == [float(VOL[3, 4, 5])]
        # or the two files as two file parts of one POST (what the page sends for two dropped files)
        r = client.post("/volumes", files=[("file", (lone, header)), ("file", ("scan.raw", data))])
        assert r.status_code == 201, r.text
        assert r.json()["dims"] == [6, 5, 4]
    # the data file missing from the parts: named
    r = client.post("/volumes", files=[("file", ("scan.mhd", header)), ("file", ("other.raw", data))])
    assert r.status_code == 400 and "scan.raw" in r.json()["detail"] and "other.raw" in r.json()["detail"]


def test_detached_nrrd_as_two_file_parts(client):
    head = (b"NRRD0004\ntype: short\ndimension: 3\nsizes: 6 5 4\nendian: little\nencoding: raw\n"
            b"data file: v.raw\n")
    r = client.post("/volumes",
                    files=[("file", ("v.nhdr", head)), ("file", ("v.raw", VOL.astype("<i2").tobytes()))])
    assert r.status_code == 201, r.text
    assert r.json()["range"] == [float(VOL.min()), float(VOL.max())]
