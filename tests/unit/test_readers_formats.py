"""NRRD, MetaImage, NIfTI, TIFF, raw and image-stack readers, on files written by each format's own library.

Expected geometry and values come from what that library reports about the file it wrote (converted from
LPS to RAS where the format is LPS), never from the reader under test.
"""

from __future__ import annotations

import gzip

import numpy as np
import pytest

from server.volumes.readers import read_volume
from tests.unit.test_readers_fixtures import LPS_TO_RAS, asymmetric_volume, png_bytes, zip_bytes

# an oblique, right-handed direction (columns = axes) and anisotropic spacing
_a, _b = np.radians(25), np.radians(-40)
OBLIQUE = (np.array([[np.cos(_a), -np.sin(_a), 0], [np.sin(_a), np.cos(_a), 0], [0, 0, 1]])
           @ np.array([[1, 0, 0], [0, np.cos(_b), -np.sin(_b)], [0, np.sin(_b), np.cos(_b)]]))  # fmt: skip
SPACING = [0.7, 1.1, 2.3]
ORIGIN = [12.5, -30.0, 41.0]


def read(path, fields=None, max_bytes=1 << 30, name=None):
    return read_volume(path, name or path.name, fields or {}, max_bytes)


def assert_geometry(loaded, spacing, origin, direction):
    assert loaded.spacing == pytest.approx(spacing, abs=1e-6)
    assert loaded.origin == pytest.approx(origin, abs=1e-6)
    assert np.allclose(loaded.direction, direction, atol=1e-6)


# -- NRRD (pynrrd) ---------------------------------------------------------------------------------------
def nrrd_header(encoding="gzip", space="left-posterior-superior"):
    m = OBLIQUE * np.asarray(SPACING)  # columns = axes
    return {"space": space, "space directions": m.T.tolist(), "space origin": ORIGIN, "encoding": encoding}


@pytest.mark.parametrize("encoding", ["gzip", "raw", "bzip2", "ascii"])
def test_nrrd_encodings_lps(tmp_path, encoding):
    import nrrd

    vol = asymmetric_volume((5, 6, 7), np.int16)
    path = tmp_path / "v.nrrd"
    nrrd.write(str(path), vol, nrrd_header(encoding), index_order="C")
    data, header = nrrd.read(str(path), index_order="C")  # what the library reports
    loaded = read(path)
    assert np.array_equal(loaded.data, data) and np.array_equal(loaded.data, vol)
    m = np.asarray(header["space directions"], dtype=float).T
    assert_geometry(loaded, np.linalg.norm(m, axis=0), LPS_TO_RAS @ header["space origin"],
                    LPS_TO_RAS @ (m / np.linalg.norm(m, axis=0)))  # fmt: skip


def test_nrrd_ras_space_is_taken_as_is(tmp_path):
    import nrrd

    vol = asymmetric_volume((3, 4, 5), np.uint8)
    path = tmp_path / "v.nrrd"
    nrrd.write(str(path), vol, nrrd_header("raw", "right-anterior-superior"), index_order="C")
    assert_geometry(read(path), SPACING, ORIGIN, OBLIQUE)


def test_nrrd_detached_header_in_zip(tmp_path):
    import nrrd

    vol = asymmetric_volume((4, 5, 6), np.float32)
    nrrd.write(str(tmp_path / "v.nhdr"), vol, nrrd_header("gzip"), index_order="C")
    header = nrrd.read_header(str(tmp_path / "v.nhdr"))
    data_name = header["data file"]
    members = {
        "v/v.nhdr": (tmp_path / "v.nhdr").read_bytes(),
        f"v/{data_name}": (tmp_path / data_name).read_bytes(),
    }
    (tmp_path / "v.zip").write_bytes(zip_bytes(members))
    loaded = read(tmp_path / "v.zip")
    assert np.array_equal(loaded.data, vol)
    assert_geometry(loaded, SPACING, LPS_TO_RAS @ ORIGIN, LPS_TO_RAS @ OBLIQUE)


def test_nrrd_detached_header_alone_never_opens_server_paths(tmp_path):
    text = "NRRD0004\ntype: uint8\ndimension: 3\nsizes: 2 2 2\nencoding: raw\ndata file: /etc/hostname\n"
    (tmp_path / "evil.nhdr").write_text(text)
    with pytest.raises(Exception) as err:
        read(tmp_path / "evil.nhdr")
    assert err.value.status == 400 and ".zip" in err.value.message


def test_nrrd_4d_frames_and_index(tmp_path):
    import nrrd

    vol4 = np.stack([asymmetric_volume((3, 4, 5), np.int16, seed=s) for s in range(3)])  # (t, z, y, x)
    header = nrrd_header("gzip")
    header["space directions"] = [*nrrd_header()["space directions"], [np.nan] * 3]  # the slowest axis: time
    header["kinds"] = ["domain", "domain", "domain", "list"]
    path = tmp_path / "v.nrrd"
    nrrd.write(str(path), vol4, header, index_order="C")
    loaded = read(path)  # without index: every frame, (frames, nz, ny, nx)
    assert np.array_equal(loaded.data, vol4) and loaded.frame_interval_s is None
    assert np.array_equal(read(path, {"index": "2"}).data, vol4[2])
    # a time axis with its step in ms says the frame interval
    header["kinds"], header["spacings"] = ["domain", "domain", "domain", "time"], [np.nan] * 3 + [1500.0]
    header["units"] = ["", "", "", "ms"]
    nrrd.write(str(path), vol4, header, index_order="C")
    loaded = read(path)
    assert np.array_equal(loaded.data, vol4) and loaded.frame_interval_s == pytest.approx(1.5)
    # the time axis first (NRRD's fastest axis): frames still come first in the array
    header["kinds"] = ["time", "domain", "domain", "domain"]
    header["space directions"] = [[np.nan] * 3, *nrrd_header()["space directions"]]
    header.pop("spacings"), header.pop("units")
    nrrd.write(str(path), np.ascontiguousarray(np.moveaxis(vol4, 0, -1)), header, index_order="C")
    assert np.array_equal(read(path).data, vol4)
    # other non-spatial kinds are not frames
    header["kinds"] = ["vector", "domain", "domain", "domain"]
    nrrd.write(str(path), np.ascontiguousarray(np.moveaxis(vol4, 0, -1)), header, index_order="C")
    with pytest.raises(Exception) as err:
        read(path)
    assert err.value.status == 422 and "index" in err.value.message and "vector" in err.value.message
    assert np.array_equal(read(path, {"index": "1"}).data, vol4[1])


def test_nrrd_truncated_gzip_is_400(tmp_path):
    import nrrd

    path = tmp_path / "v.nrrd"
    nrrd.write(str(path), asymmetric_volume((20, 20, 20), np.int16), nrrd_header("gzip"), index_order="C")
    path.write_bytes(path.read_bytes()[:-200])
    with pytest.raises(Exception) as err:
        read(path)
    assert err.value.status == 400 and "truncated" in err.value.message


# -- MetaImage (SimpleITK) -------------------------------------------------------------------------------
def sitk_image(vol):
    import SimpleITK as sitk

    img = sitk.GetImageFromArray(vol)  # (z, y, x) array -> an image of size (x, y, z)
    img.SetSpacing(SPACING)
    img.SetOrigin(ORIGIN)  # LPS
    img.SetDirection(OBLIQUE.ravel().tolist())  # row-major D: columns are axes
    return img


def sitk_expected(path):
    """Geometry and array as SimpleITK reads the file, converted to RAS."""
    import SimpleITK as sitk

    img = sitk.ReadImage(str(path))
    d = np.asarray(img.GetDirection()).reshape(3, 3)
    return sitk.GetArrayFromImage(img), img.GetSpacing(), LPS_TO_RAS @ img.GetOrigin(), LPS_TO_RAS @ d


@pytest.mark.parametrize("compress", [False, True])
@pytest.mark.parametrize("dtype", [np.uint8, np.int16, np.uint16, np.float32, np.float64, np.int32])
def test_metaimage_mha_written_by_simpleitk(tmp_path, dtype, compress):
    import SimpleITK as sitk

    vol = asymmetric_volume((4, 5, 6), dtype)
    path = tmp_path / "v.mha"
    sitk.WriteImage(sitk_image(vol), str(path), compress)
    arr, spacing, origin, direction = sitk_expected(path)
    loaded = read(path)
    assert loaded.data.dtype == arr.dtype and np.array_equal(loaded.data, arr)
    assert_geometry(loaded, spacing, origin, direction)
    assert "TransformMatrix" in path.read_bytes()[:2000].decode("latin-1")


@pytest.mark.parametrize("compress", [False, True])
def test_metaimage_mhd_and_raw_in_zip(tmp_path, compress):
    import SimpleITK as sitk

    vol = asymmetric_volume((3, 4, 5), np.int16)
    sitk.WriteImage(sitk_image(vol), str(tmp_path / "head.mhd"), compress)
    members = {f"scan/{p.name}": p.read_bytes() for p in tmp_path.iterdir()}
    assert len(members) == 2  # header + .raw (or .zraw)
    (tmp_path / "scan.zip").write_bytes(zip_bytes(members))
    arr, spacing, origin, direction = sitk_expected(tmp_path / "head.mhd")
    loaded = read(tmp_path / "scan.zip")
    assert np.array_equal(loaded.data, arr)
    assert_geometry(loaded, spacing, origin, direction)


def test_metaimage_by_hand_big_endian_4d(tmp_path):
    vol4 = np.stack([asymmetric_volume((3, 4, 5), np.int16, seed=s) for s in range(2)])
    head = ("ObjectType = Image\nNDims = 4\nDimSize = 5 4 3 2\nElementType = MET_SHORT\n"
            "BinaryDataByteOrderMSB = True\nElementSpacing = 0.5 0.75 2 1\nOffset = 1 2 3 0\n"
            "TransformMatrix = 0 1 0 0 -1 0 0 0 0 0 1 0 0 0 0 1\nElementDataFile = LOCAL\n")  # fmt: skip
    path = tmp_path / "v.mha"
    path.write_bytes(head.encode() + vol4.astype(">i2").tobytes())
    assert np.array_equal(read(path).data, vol4)  # every frame without index
    loaded = read(path, {"index": "1"})
    assert np.array_equal(loaded.data, vol4[1])
    # axis i runs along LPS +y, j along LPS -x: RAS columns (0,-1,0) and (1,0,0)
    assert_geometry(loaded, [0.5, 0.75, 2], [-1, -2, 3], [[0, 1, 0], [-1, 0, 0], [0, 0, 1]])


def test_metaimage_truncated_and_detached_alone(tmp_path):
    import SimpleITK as sitk

    path = tmp_path / "v.mha"
    sitk.WriteImage(sitk_image(asymmetric_volume((4, 5, 6), np.int16)), str(path))
    path.write_bytes(path.read_bytes()[:-10])
    with pytest.raises(Exception, match="truncated"):
        read(path)
    (tmp_path / "d.mhd").write_text(
        "NDims = 3\nDimSize = 2 2 2\nElementType = MET_UCHAR\nElementDataFile = /etc/hostname\n"
    )
    with pytest.raises(Exception, match=r"\.zip"):
        read(tmp_path / "d.mhd")


# -- NIfTI (nibabel) -------------------------------------------------------------------------------------
def nifti(tmp_path, data, name="v.nii.gz", **header):
    import nibabel as nib

    img = nib.Nifti1Image(data, None)
    for key, value in header.items():
        if key in ("sform", "qform"):
            getattr(img, f"set_{key}")(value[0], code=value[1])
        else:
            img.header[key] = value
    nib.save(img, str(tmp_path / name))
    return tmp_path / name


def affine(direction, spacing, origin):
    m = np.eye(4)
    m[:3, :3] = np.asarray(direction) * spacing
    m[:3, 3] = origin
    return m


def test_nifti_sform_wins_when_coded_else_qform(tmp_path):
    import nibabel as nib

    data = asymmetric_volume((5, 6, 7), np.int16).transpose(2, 1, 0)  # nibabel arrays are (i, j, k)
    q = affine(OBLIQUE, SPACING, ORIGIN)
    s = affine(np.eye(3), [2, 2, 2], [1, 2, 3])
    both = nifti(tmp_path, data, "a.nii", sform=(s, 2), qform=(q, 1))
    assert_geometry(read(both), [2, 2, 2], [1, 2, 3], np.eye(3))
    assert np.allclose(nib.load(str(both)).affine, s)
    qonly = nifti(tmp_path, data, "b.nii", sform=(s, 0), qform=(q, 1))
    loaded = read(qonly)
    assert_geometry(loaded, SPACING, ORIGIN, OBLIQUE)
    assert np.array_equal(loaded.data, data.transpose(2, 1, 0))


def test_nifti_scaling_becomes_float32(tmp_path):
    data = asymmetric_volume((3, 4, 5), np.int16).transpose(2, 1, 0)
    path = nifti(tmp_path, data, scl_slope=0.5, scl_inter=-10)
    loaded = read(path)
    assert loaded.data.dtype == np.float32
    assert np.allclose(loaded.data, data.transpose(2, 1, 0) * 0.5 - 10)


def test_nifti_4d_index_and_truncation(tmp_path):
    data = np.stack(
        [asymmetric_volume((3, 4, 5), np.uint8, seed=s).transpose(2, 1, 0) for s in range(3)], axis=-1
    )
    path = nifti(tmp_path, data)
    assert np.array_equal(read(path).data, data.transpose(3, 2, 1, 0))  # every frame without index
    assert np.array_equal(read(path, {"index": "2"}).data, data[..., 2].transpose(2, 1, 0))
    with pytest.raises(Exception, match=r"index must be in \[0, 2\]"):
        read(path, {"index": "3"})
    big = nifti(tmp_path, asymmetric_volume((30, 30, 30), np.int16), "big.nii.gz")
    raw = gzip.decompress(big.read_bytes())
    big.write_bytes(gzip.compress(raw[: len(raw) // 2]))
    with pytest.raises(Exception) as err:
        read(big)
    assert err.value.status == 400 and "truncated" in err.value.message


# -- TIFF (tifffile) -------------------------------------------------------------------------------------
def test_multipage_tiff_stack(tmp_path):
    import tifffile

    vol = asymmetric_volume((5, 6, 7), np.uint16)
    tifffile.imwrite(tmp_path / "s.tif", vol)
    assert np.array_equal(tifffile.imread(tmp_path / "s.tif"), vol)
    loaded = read(
        tmp_path / "s.tif", {"pixel_spacing": "[0.2, 0.3]", "slice_spacing": "1.5", "origin": "[1, 2, 3]"}
    )
    assert loaded.data.dtype == np.uint16 and np.array_equal(loaded.data, vol)
    assert_geometry(loaded, [0.2, 0.3, 1.5], [1, 2, 3], np.eye(3))


def test_tiff_pages_appended_one_by_one(tmp_path):
    import tifffile

    vol = asymmetric_volume((4, 5, 6), np.float32)
    for page in vol:
        tifffile.imwrite(tmp_path / "a.tif", page, append=True)
    assert len(tifffile.TiffFile(tmp_path / "a.tif").series) == 4  # what the library makes of it
    assert np.array_equal(read(tmp_path / "a.tif").data, vol)
    tifffile.imwrite(tmp_path / "a.tif", np.zeros((3, 3), np.float32), append=True)
    with pytest.raises(Exception, match="differing shapes"):
        read(tmp_path / "a.tif")


def test_tiff_hyperstack_index_and_rgb(tmp_path):
    import tifffile

    vol4 = np.stack([asymmetric_volume((3, 4, 5), np.uint8, seed=s) for s in range(2)])
    tifffile.imwrite(tmp_path / "h.tif", vol4, imagej=True, metadata={"axes": "TZYX"})
    assert np.array_equal(read(tmp_path / "h.tif").data, vol4)  # every frame without index
    assert np.array_equal(read(tmp_path / "h.tif", {"index": "1"}).data, vol4[1])
    rgb = np.stack([asymmetric_volume((3, 4, 5), np.uint16, seed=s) for s in range(3)], axis=-1)
    tifffile.imwrite(tmp_path / "c.tif", rgb, photometric="rgb")
    assert np.array_equal(read(tmp_path / "c.tif", {"component": "g"}).data, rgb[..., 1])
    luma = read(tmp_path / "c.tif").data
    assert luma.dtype == np.uint16
    assert np.array_equal(luma, np.rint(rgb @ [0.299, 0.587, 0.114]).astype(np.uint16))


# -- raw -------------------------------------------------------------------------------------------------
def test_raw_bytes(tmp_path):
    vol = asymmetric_volume((3, 4, 5), np.int16)
    (tmp_path / "v.raw").write_bytes(vol.astype(">i2").tobytes())
    fields = {"dims": "[5, 4, 3]", "dtype": "int16", "byte_order": "big", "spacing": "[1, 2, 3]"}
    loaded = read(tmp_path / "v.raw", fields)
    assert np.array_equal(loaded.data, vol) and loaded.spacing == [1, 2, 3]
    with pytest.raises(Exception, match="dims"):
        read(tmp_path / "v.raw", {"dtype": "int16"})
    with pytest.raises(Exception, match="has 120 bytes but"):
        read(tmp_path / "v.raw", {**fields, "dims": "[5, 4, 2]"})
    with pytest.raises(Exception, match="truncated"):
        read(tmp_path / "v.raw", {**fields, "dims": "[5, 4, 4]"})
    with pytest.raises(Exception, match="byte_order"):
        read(tmp_path / "v.raw", {**fields, "byte_order": "middle"})


# -- image stacks (Pillow) -------------------------------------------------------------------------------
def stack_zip(tmp_path, slices, fmt="PNG", ext="png", order=None):
    names = [f"img/slice{k + 1}.{ext}" for k in range(len(slices))]  # slice1 .. slice12: natural order
    order = order if order is not None else np.random.default_rng(1).permutation(len(slices))
    (tmp_path / "s.zip").write_bytes(zip_bytes({names[k]: png_bytes(slices[k], fmt) for k in order}))
    return tmp_path / "s.zip"


def test_png_stack_8_and_16_bit_natural_order(tmp_path):
    for dtype in (np.uint8, np.uint16):
        vol = asymmetric_volume((12, 5, 7), dtype)
        loaded = read(stack_zip(tmp_path, list(vol)), {"pixel_spacing": "0.5", "slice_spacing": "2"})
        assert loaded.data.dtype == dtype and np.array_equal(loaded.data, vol)  # row 0 is j = 0
        assert loaded.spacing == [0.5, 0.5, 2.0]


def test_rgb_stack_luminance_component_and_ppi(tmp_path):
    rgb = np.stack([asymmetric_volume((3, 5, 6), np.uint16, seed=s) % 256 for s in range(3)], axis=-1).astype(
        np.uint8
    )
    path = stack_zip(tmp_path, list(rgb))
    from PIL import Image

    expected = np.stack([np.asarray(Image.fromarray(s).convert("L")) for s in rgb])  # Pillow's own luminance
    loaded = read(path, {"ppi": "254", "slice_spacing": "1"})
    assert np.abs(loaded.data.astype(int) - expected).max() <= 1
    assert loaded.spacing == pytest.approx([0.1, 0.1, 1.0])
    assert np.array_equal(read(path, {"component": "b"}).data, rgb[..., 2])
    assert np.array_equal(read(path, {"component": "0"}).data, rgb[..., 0])
    with pytest.raises(Exception, match="component"):
        read(path, {"component": "alpha"})
    with pytest.raises(Exception, match="not both"):
        read(path, {"ppi": "300", "pixel_spacing": "1"})


def test_jpeg_and_tiff_slices(tmp_path):
    vol = (asymmetric_volume((3, 16, 16), np.uint16) // 8 % 256).astype(np.uint8)
    loaded = read(stack_zip(tmp_path, list(vol), "JPEG", "jpg"))
    assert loaded.data.shape == vol.shape and loaded.data.dtype == np.uint8
    assert np.abs(loaded.data.astype(int) - vol).mean() < 20  # lossy
    import tifffile

    wide = asymmetric_volume((3, 4, 5), np.uint16)
    members = {}
    for k, s in enumerate(wide):
        p = tmp_path / f"t{k}.tif"
        tifffile.imwrite(p, s)
        members[f"t{k}.tif"] = p.read_bytes()
    (tmp_path / "t.zip").write_bytes(zip_bytes(members))
    assert np.array_equal(read(tmp_path / "t.zip").data, wide)


def test_differing_slice_sizes_are_refused(tmp_path):
    slices = [np.zeros((5, 6), np.uint8), np.zeros((5, 6), np.uint8), np.zeros((6, 5), np.uint8)]
    with pytest.raises(Exception) as err:
        read(stack_zip(tmp_path, slices, order=[0, 1, 2]))
    assert err.value.status == 422 and "differ in size" in err.value.message


def test_single_file_inside_a_zip(tmp_path):
    import nibabel as nib

    vol = asymmetric_volume((3, 4, 5), np.int16)
    nib.save(
        nib.Nifti1Image(vol.transpose(2, 1, 0), affine(OBLIQUE, SPACING, ORIGIN)), str(tmp_path / "v.nii.gz")
    )
    members = {"export/v.nii.gz": (tmp_path / "v.nii.gz").read_bytes(), "export/notes.txt": b"hello"}
    (tmp_path / "v.zip").write_bytes(zip_bytes(members))
    loaded = read(tmp_path / "v.zip")
    assert np.array_equal(loaded.data, vol)
    assert_geometry(loaded, SPACING, ORIGIN, OBLIQUE)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["v.nii.gz", "v.zip"]  # the temporary copy is gone


def test_nifti_units_in_metres_become_mm(tmp_path):
    data = asymmetric_volume((3, 4, 5), np.uint8).transpose(2, 1, 0)
    path = nifti(tmp_path, data, "m.nii", sform=(affine(np.eye(3), [0.001, 0.002, 0.003], [0.1, 0, 0]), 1))
    import nibabel as nib

    img = nib.load(str(path))
    img.header.set_xyzt_units(xyz="meter")
    nib.save(img, str(path))
    loaded = read(path)  # the sform is stored as float32: compare relatively
    assert loaded.spacing == pytest.approx([1, 2, 3], rel=1e-6)
    assert loaded.origin == pytest.approx([100, 0, 0], rel=1e-6)
