"""POST /volumes in every format: real volumes against nibabel, and one object in many formats.

The same oblique, anisotropic object is written by each format's own library (nibabel, pynrrd, SimpleITK,
pydicom, tifffile, Pillow, plain bytes) and uploaded; every upload must report the same metadata and give
the same probe values at the same world points as the .npy upload with explicit geometry.
"""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
from fastapi.testclient import TestClient

from server.config import Settings
from server.main import create_app
from tests.conftest import CH2, npy_bytes, upload_file
from tests.unit.test_readers_fixtures import LPS_TO_RAS, asymmetric_volume, dicom_series, png_bytes, zip_bytes

_a, _b = np.radians(35), np.radians(15)
D = (np.array([[np.cos(_a), -np.sin(_a), 0], [np.sin(_a), np.cos(_a), 0], [0, 0, 1]])
     @ np.array([[1, 0, 0], [0, np.cos(_b), -np.sin(_b)], [0, np.sin(_b), np.cos(_b)]]))  # fmt: skip
SPACING = np.array([0.75, 1.25, 2.0])
ORIGIN = np.array([-20.0, 15.0, 33.0])  # RAS
VOL = asymmetric_volume((6, 7, 9), np.uint16)  # (nz, ny, nx)
GEOMETRY = {"spacing": json.dumps(SPACING.tolist()), "origin": json.dumps(ORIGIN.tolist()),
            "direction": json.dumps(D.tolist())}  # fmt: skip


def post(client, name: str, data: bytes, **fields):
    r = client.post("/volumes", files={"file": (name, data)}, data=fields)
    return r


def as_nifti(tmp_path) -> bytes:
    import nibabel as nib

    aff = np.eye(4)
    aff[:3, :3], aff[:3, 3] = D * SPACING, ORIGIN
    img = nib.Nifti1Image(VOL.transpose(2, 1, 0), aff)
    nib.save(img, str(tmp_path / "v.nii.gz"))
    return (tmp_path / "v.nii.gz").read_bytes()


def as_nrrd(tmp_path) -> bytes:
    import nrrd

    header = {"space": "left-posterior-superior", "space directions": (LPS_TO_RAS @ D * SPACING).T.tolist(),
              "space origin": (LPS_TO_RAS @ ORIGIN).tolist(), "encoding": "gzip"}  # fmt: skip
    nrrd.write(str(tmp_path / "v.nrrd"), VOL, header, index_order="C")
    return (tmp_path / "v.nrrd").read_bytes()


def as_mha(tmp_path) -> bytes:
    import SimpleITK as sitk

    img = sitk.GetImageFromArray(VOL)
    img.SetSpacing(SPACING.tolist())
    img.SetOrigin((LPS_TO_RAS @ ORIGIN).tolist())
    img.SetDirection((LPS_TO_RAS @ D).ravel().tolist())
    sitk.WriteImage(img, str(tmp_path / "v.mha"), True)
    return (tmp_path / "v.mha").read_bytes()


def as_dicom(tmp_path) -> bytes:
    lps = LPS_TO_RAS @ D  # columns: i, j, normal (a rotation, so the normal is i x j)
    ori = np.concatenate([lps[:, 0], lps[:, 1]])
    origin = LPS_TO_RAS @ ORIGIN
    files = dicom_series(
        VOL, origin=origin, orientation=ori, dz=SPACING[2], pixel_spacing=(SPACING[1], SPACING[0])
    )
    return zip_bytes(files)


def as_tiff(tmp_path) -> bytes:
    import tifffile

    buf = io.BytesIO()
    tifffile.imwrite(buf, VOL, photometric="minisblack")
    return buf.getvalue()


def as_png_stack(tmp_path) -> bytes:
    return zip_bytes({f"s{k}.png": png_bytes(VOL[k]) for k in range(VOL.shape[0])})


FORMATS = {
    "v.nii.gz": (as_nifti, {}),
    "v.nrrd": (as_nrrd, {}),
    "v.mha": (as_mha, {}),
    "dicom.zip": (as_dicom, {}),
    "v.tif": (as_tiff, GEOMETRY),
    "png.zip": (
        as_png_stack,
        {
            "pixel_spacing": json.dumps(SPACING[:2].tolist()),
            "slice_spacing": "2.0",
            "origin": GEOMETRY["origin"],
            "direction": GEOMETRY["direction"],
        },
    ),
    "v.raw": (
        lambda _: VOL.astype(">u2").tobytes(),
        {**GEOMETRY, "dims": "[9, 7, 6]", "dtype": "uint16", "byte_order": "big"},
    ),
}


@pytest.fixture
def points():
    rng = np.random.default_rng(5)
    ijk = rng.uniform(0, 1, size=(40, 3)) * (np.array(VOL.shape[::-1]) - 1)
    ijk[:4] = [[0, 0, 0], [8, 6, 5], [3, 2, 1], [8, 0, 5]]
    # corners nudged inside: DICOM prints its cosines and positions to 6 decimals, which moves edges by ~1e-6
    ijk = np.clip(ijk, 1e-3, np.array(VOL.shape[::-1]) - 1 - 1e-3)
    return (ORIGIN + (ijk * SPACING) @ D.T).tolist()


@pytest.mark.parametrize("filename", list(FORMATS))
def test_a_label_volume_uploads_in_every_format(client, tmp_path, filename, monkeypatch):
    """`is_labels` is a field of the upload, not of a format: the same labels in NIfTI, NRRD, DICOM, ...
    list the same segments (the distinct labels) and geometry as the .npy upload, and draw as `labels`."""
    labels = (VOL % 5).astype(np.uint16)  # five labels over the oblique, anisotropic object's grid
    writer, fields = FORMATS[filename]
    base = post(client, "v.npy", npy_bytes(labels), is_labels="true", **GEOMETRY)
    assert base.status_code == 201, base.text
    monkeypatch.setitem(globals(), "VOL", labels)  # what the format's writer writes
    r = post(client, filename, writer(tmp_path), is_labels="true", **fields)
    assert r.status_code == 201, r.text
    meta, ref = r.json(), base.json()
    assert meta["is_labels"] is True and meta["segments"] == ref["segments"]
    assert [s["label"] for s in meta["segments"]] == [int(v) for v in np.unique(labels) if v != 0]
    assert np.allclose(meta["origin"], ORIGIN, atol=1e-5) and np.allclose(meta["direction"], D, atol=1e-5)
    centre = ORIGIN + D @ ((np.array(VOL.shape[::-1]) - 1) / 2 * SPACING)
    scene = {"width": 16, "height": 16, "format": "npy", "mode": "mip",
             "camera": {"position": (centre + [0, 0, 40]).tolist(), "target": centre.tolist(),
                        "up": [0, 1, 0],
                        "fov_deg": 40},
             "transfer_function": {"color": [[0, 0, 0, 0], [4, 1, 1, 1]], "opacity": [[0, 1], [4, 1]]}}
    drawn = []
    for vid in (meta["id"], ref["id"]):
        r = client.post(f"/volumes/{ref['id']}/render", json={**scene, "labels": {
            "volume_id": vid, "segments": [{"label": 4, "color": [0, 0, 0], "opacity": 0}]}})
        assert r.status_code == 200, r.text
        drawn.append(r.content)
    plain = client.post(f"/volumes/{ref['id']}/render", json=scene).content
    assert drawn[0] == drawn[1] != plain  # the two uploads mask the same points (the brightest label)


@pytest.mark.parametrize("filename", list(FORMATS))
def test_one_object_in_every_format_probes_the_same(client, tmp_path, filename, points):
    base = post(client, "v.npy", npy_bytes(VOL), **GEOMETRY)
    assert base.status_code == 201, base.text
    writer, fields = FORMATS[filename]
    r = post(client, filename, writer(tmp_path), **fields)
    assert r.status_code == 201, r.text
    meta, ref = r.json(), base.json()
    assert set(meta) == set(ref)  # every loader reports the same metadata shape
    assert meta["dims"] == [9, 7, 6] and meta["dtype"] == "uint16" and meta["range"] == ref["range"]
    assert np.allclose(meta["spacing"], SPACING, atol=1e-5)
    assert np.allclose(meta["origin"], ORIGIN, atol=1e-5)
    assert np.allclose(meta["direction"], D, atol=1e-5)
    for interpolation in ("nearest", "linear"):
        body = {"points": points, "interpolation": interpolation}
        want = client.post(f"/volumes/{ref['id']}/probe", json=body).json()["values"]
        got = client.post(f"/volumes/{meta['id']}/probe", json=body).json()["values"]
        assert None not in want
        assert np.allclose(got, want, atol=1e-2), filename


def aligned_sform_nifti(path):
    """A second NIfTI header style beside ch2's (sform code 4, "MNI"): the MNI152 2009a template's traits,
    uint8, unscaled (scl_slope NaN), an sform with code 2 ("aligned") and no qform, unequal odd dims; here
    also oblique and anisotropic. Its voxels are a sub-sampled crop of the real head."""
    import nibabel as nib

    data = np.ascontiguousarray(np.asanyarray(nib.load(str(CH2)).dataobj)[4:173:2, 9:202:3, 3:180:2])
    zooms = np.array([2.0, 1.5, 2.5])
    affine = np.eye(4)
    affine[:3, :3] = D @ np.diag(zooms)
    affine[:3, 3] = [-83.0, -112.5, -60.25]
    img = nib.Nifti1Image(data, affine)
    img.set_sform(affine, code="aligned")
    img.set_qform(None, code="unknown")
    img.header.set_zooms(zooms)
    nib.save(img, str(path))
    hdr = nib.load(str(path)).header  # the traits that matter, as written
    assert (int(hdr["sform_code"]), int(hdr["qform_code"]), hdr.get_data_dtype()) == (2, 0, np.uint8)
    assert np.isnan(hdr["scl_slope"]) and len(set(data.shape)) == 3 and all(n % 2 for n in data.shape)
    return path


@pytest.mark.parametrize("which", ["ch2", "aligned-sform"])
def test_real_volumes_match_nibabel(client, tmp_path, which):
    path = CH2 if which == "ch2" else aligned_sform_nifti(tmp_path / "aligned.nii.gz")
    import nibabel as nib

    img = nib.load(str(path))
    data = np.asanyarray(img.dataobj)
    zooms = np.asarray(img.header.get_zooms()[:3], dtype=float)
    r = upload_file(client, path)
    assert r.status_code == 201, r.text
    meta = r.json()
    assert meta["dims"] == list(img.shape)
    assert meta["spacing"] == pytest.approx(zooms.tolist())
    assert meta["origin"] == pytest.approx(img.affine[:3, 3].tolist())
    assert np.allclose(meta["direction"], img.affine[:3, :3] / zooms)
    rng = np.random.default_rng(2)
    ijk = rng.integers(0, np.array(img.shape) - 1, size=(50, 3))
    world = (img.affine @ np.c_[ijk, np.ones(len(ijk))].T).T[:, :3]
    got = client.post(
        f"/volumes/{meta['id']}/probe", json={"points": world.tolist(), "interpolation": "nearest"}
    )
    assert got.json()["values"] == [float(data[i, j, k]) for i, j, k in ijk]


def test_real_volume_through_simpleitk_as_metaimage_probes_the_same(client, tmp_path):
    """ITK reads ch2.nii.gz its own way and writes .mha (LPS); both uploads must agree in world space."""
    import SimpleITK as sitk

    sitk.WriteImage(sitk.ReadImage(str(CH2)), str(tmp_path / "ch2.mha"), True)
    a = upload_file(client, CH2).json()
    b = upload_file(client, tmp_path / "ch2.mha").json()
    for key in ("dims", "spacing", "origin", "direction", "range"):
        assert np.allclose(a[key], b[key]), key
    rng = np.random.default_rng(3)
    pts = (np.array(a["origin"]) + rng.uniform(0, 1, (200, 3)) * (np.array(a["dims"]) - 1)).tolist()
    va = client.post(f"/volumes/{a['id']}/probe", json={"points": pts}).json()["values"]
    vb = client.post(f"/volumes/{b['id']}/probe", json={"points": pts}).json()["values"]
    assert va == vb and sum(v is not None and v > 0 for v in va) > 50


def test_errors_over_http(client, tmp_path):
    vol = asymmetric_volume((3, 4, 5), np.int16)
    mixed = dicom_series(vol, series_uid="1.2.3.1")
    mixed.update({k + "b": v for k, v in dicom_series(vol, series_uid="1.2.3.2").items()})
    r = post(client, "mixed.zip", zip_bytes(mixed))
    assert r.status_code == 422 and "1.2.3.1" in r.json()["detail"] and "1.2.3.2" in r.json()["detail"]
    r = post(client, "bomb.zip", zip_bytes({"a.raw": b"\0" * (16 << 20)}))
    assert r.status_code == 400 and "zip bomb" in r.json()["detail"]
    r = post(
        client,
        "t.mha",
        b"NDims = 3\nDimSize = 4 4 4\nElementType = MET_SHORT\nElementDataFile = LOCAL\n" + b"\0" * 60,
    )
    assert r.status_code == 400 and "truncated" in r.json()["detail"]
    r = post(client, "v.bmp", b"BM")
    assert r.status_code == 415 and ".zip" in r.json()["detail"] and ".mha" in r.json()["detail"]
    r = post(client, "v.raw", b"\0" * 8, dims="[2, 2, 2]")
    assert r.status_code == 422 and "dtype" in r.json()["detail"]


def test_size_limit_over_http(tmp_path):
    settings = Settings(data_dir=tmp_path / "data", demo_volume=False, max_volume_bytes=10_000)
    with TestClient(create_app(settings)) as c:
        head = b"NDims = 3\nDimSize = 100 100 100\nElementType = MET_UCHAR\nElementDataFile = LOCAL\n"
        r = post(c, "big.mha", head)
        assert r.status_code == 413 and "limit" in r.json()["detail"]
        slices = zip_bytes({f"{k}.png": png_bytes(np.zeros((40, 40), np.uint8)) for k in range(8)})
        assert post(c, "s.zip", slices).status_code == 413
