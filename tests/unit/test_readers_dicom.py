"""DICOM series reader: series written with pydicom, checked against the DICOM attributes themselves.

Each check maps input samples through the standard's own formula (PS3.3 C.7.6.2.1.1, then LPS -> RAS)
and through the reader's geometry, and compares values there: a wrong axis, order or sign cannot pass.
"""

from __future__ import annotations

import io

import numpy as np
import pytest

from server.volumes.model import validate_geometry
from server.volumes.readers import read_volume
from tests.unit.test_readers_fixtures import (
    asymmetric_volume,
    dicom_series,
    dicom_slice,
    expected_dicom_world,
    oblique_orientation,
    zip_bytes,
)

PS = (0.8, 0.6)  # [row spacing, column spacing]


def load(tmp_path, files: dict[str, bytes], fields=None, max_bytes=1 << 30, name="series.zip"):
    path = tmp_path / name
    path.write_bytes(zip_bytes(files) if name.endswith(".zip") else next(iter(files.values())))
    return read_volume(path, name, fields or {}, max_bytes)


def check_against_attributes(loaded, vol, positions, orientation, slope=1.0, intercept=0.0):
    """Every input sample (i, j, slice) sits where the DICOM attributes put it, with the rescaled value."""
    g = validate_geometry(loaded.spacing, loaded.origin, loaded.direction)
    nz, ny, nx = vol.shape
    assert loaded.data.shape == vol.shape
    for k_in in range(nz):
        for i, j in [(0, 0), (nx - 1, 0), (0, ny - 1), (nx - 1, ny - 1), (nx // 2, ny // 3)]:
            world = expected_dicom_world((i, j, 0), positions[k_in], orientation, PS, np.zeros(3))
            ijk = g.world_to_index(world)
            assert np.allclose(ijk, np.rint(ijk), atol=1e-3), (ijk, k_in)
            io_, jo, ko = np.rint(ijk).astype(int)
            assert (io_, jo) == (i, j)
            assert loaded.data[ko, jo, io_] == pytest.approx(vol[k_in, j, i] * slope + intercept, abs=1e-4)


def test_axial_ct_series_in_hounsfield_units(tmp_path):
    vol = asymmetric_volume((5, 6, 8), np.uint16)
    files = dicom_series(vol, origin=(10, -20, 30), dz=2.5, slope=1, intercept=-1024, bits_stored=12)
    loaded = load(tmp_path, files)
    assert loaded.data.dtype == np.int16
    assert np.array_equal(loaded.data, vol.astype(np.int32) - 1024)
    assert loaded.spacing == pytest.approx(
        [0.6, 0.8, 2.5]
    )  # PixelSpacing[1] along i; positions, not SliceThickness
    assert loaded.origin == pytest.approx([-10, 20, 30])  # LPS -> RAS
    assert np.allclose(loaded.direction, np.diag([-1, -1, 1]))
    assert loaded.name == "test series"


def test_oblique_orientation(tmp_path):
    vol = asymmetric_volume((4, 5, 7), np.int16)
    ori = oblique_orientation(30, 20)
    normal = np.cross(ori[:3], ori[3:])
    positions = [np.array([5.0, 6.0, -7.0]) + k * 1.5 * normal for k in range(4)]
    loaded = load(tmp_path, dicom_series(vol, orientation=ori, positions=positions))
    d = np.asarray(loaded.direction)
    assert np.allclose(d[:, 0], np.diag([-1, -1, 1]) @ ori[:3], atol=1e-5)  # columns along i = IOP[:3]
    assert np.allclose(d[:, 1], np.diag([-1, -1, 1]) @ ori[3:], atol=1e-5)
    assert np.linalg.det(d) == pytest.approx(1.0)
    check_against_attributes(loaded, vol, positions, ori)


def test_negative_slice_direction_is_sorted_along_the_normal(tmp_path):
    vol = asymmetric_volume((5, 4, 6), np.int16)
    ori = np.array([1.0, 0, 0, 0, 0, -1])  # coronal: rows run inferior, normal = i x j = +y (posterior)
    normal = np.cross(ori[:3], ori[3:])
    positions = [np.array([0.0, 40.0, 0.0]) - k * 3.0 * normal for k in range(5)]  # file order runs backwards
    loaded = load(tmp_path, dicom_series(vol, orientation=ori, positions=positions, slope=2, intercept=-5))
    assert loaded.spacing[2] == pytest.approx(3.0)
    assert np.array_equal(loaded.data, vol[::-1].astype(np.int32) * 2 - 5)
    check_against_attributes(loaded, vol, positions, ori, slope=2, intercept=-5)


def test_fractional_rescale_becomes_float32(tmp_path):
    vol = asymmetric_volume((3, 4, 5), np.uint16)
    loaded = load(tmp_path, dicom_series(vol, slope=0.25, intercept=-3.5))
    assert loaded.data.dtype == np.float32
    assert np.allclose(loaded.data, vol * 0.25 - 3.5)


def test_rounded_positions_are_accepted(tmp_path):
    vol = asymmetric_volume((6, 4, 5), np.int16)
    rng = np.random.default_rng(0)
    positions = [np.array([0, 0, k * 2.0 + rng.uniform(-8e-4, 8e-4)]) for k in range(6)]  # <= 4e-4 of dz
    loaded = load(tmp_path, dicom_series(vol, positions=positions))
    assert loaded.spacing[2] == pytest.approx(2.0, abs=1e-3)


def test_gap_is_refused(tmp_path):
    vol = asymmetric_volume((6, 4, 5), np.int16)
    positions = [np.array([0, 0, z]) for z in (0, 2, 4, 6, 10, 12)]  # one slice missing
    with pytest.raises(Exception) as err:
        load(tmp_path, dicom_series(vol, positions=positions))
    assert err.value.status == 422
    assert "not uniform" in err.value.message and "missing slice" in err.value.message


def test_mixed_series_are_refused_with_a_list(tmp_path):
    vol = asymmetric_volume((3, 4, 5), np.int16)
    files = dicom_series(vol, series_uid="1.2.3.4.1", description="axial")
    more = dicom_series(vol, series_uid="1.2.3.4.2", description="scout")
    files.update({k.replace("series/", "other/"): v for k, v in more.items()})
    with pytest.raises(Exception) as err:
        load(tmp_path, files)
    assert err.value.status == 422
    msg = err.value.message
    assert "2 DICOM series" in msg and "1.2.3.4.1" in msg and "1.2.3.4.2" in msg and "'scout'" in msg


def test_duplicate_positions_and_gantry_tilt_are_refused(tmp_path):
    vol = asymmetric_volume((3, 4, 5), np.int16)
    same = [np.array([0, 0, 0]), np.array([0, 0, 2]), np.array([0, 0, 2])]
    with pytest.raises(Exception, match="same position"):
        load(tmp_path, dicom_series(vol, positions=same))
    tilted = [np.array([0, k * 0.5, k * 2.0]) for k in range(3)]  # positions drift along y: sheared grid
    with pytest.raises(Exception, match="shift in-plane"):
        load(tmp_path, dicom_series(vol, positions=tilted))


def test_non_dicom_members_are_skipped(tmp_path):
    vol = asymmetric_volume((3, 4, 5), np.int16)
    files = dicom_series(vol)
    files["README.txt"] = b"exported by a test"
    files["__MACOSX/series/._IM0000"] = b"\0\5\26\7junk"
    assert np.array_equal(load(tmp_path, files).data, vol)


@pytest.mark.parametrize("syntax_name", ["RLELossless", "JPEG2000Lossless"])
def test_compressed_series_decode(tmp_path, syntax_name):
    from pydicom import uid

    vol = asymmetric_volume((3, 40, 48), np.uint16)  # JPEG 2000 needs tiles larger than its resolutions
    files = dicom_series(vol, syntax=getattr(uid, syntax_name), slope=1, intercept=-1024)
    assert np.array_equal(load(tmp_path, files).data, vol.astype(np.int32) - 1024)


def test_undecodable_syntax_is_refused_by_name(tmp_path):
    import pydicom
    from pydicom.encaps import encapsulate
    from pydicom.uid import MPEG2MPML

    files = {}
    for k in range(2):
        ds = pydicom.dcmread(
            io.BytesIO(dicom_slice(np.zeros((4, 4), np.uint16), (0, 0, k), (1, 0, 0, 0, 1, 0)))
        )
        ds.file_meta.TransferSyntaxUID = MPEG2MPML
        ds.PixelData = encapsulate([b"\0" * 16])
        ds["PixelData"].VR = "OB"
        buf = io.BytesIO()
        ds.save_as(buf, enforce_file_format=True)
        files[f"IM{k}"] = buf.getvalue()
    with pytest.raises(Exception) as err:
        load(tmp_path, files)
    assert err.value.status == 415
    assert "MPEG2" in err.value.message


def test_truncated_slice_is_400(tmp_path):
    vol = asymmetric_volume((3, 16, 16), np.int16)
    files = dicom_series(vol, shuffle=False)
    files["series/IM0001"] = files["series/IM0001"][:-100]
    with pytest.raises(Exception) as err:
        load(tmp_path, files)
    assert err.value.status == 400
    assert "IM0001" in err.value.message


def test_multiframe_file(tmp_path):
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
    shared.PlaneOrientationSequence[0].ImageOrientationPatient = [0, 1, 0, 0, 0, -1]  # sagittal
    shared.PixelMeasuresSequence = Sequence([Dataset()])
    shared.PixelMeasuresSequence[0].PixelSpacing = list(PS)
    ds.SharedFunctionalGroupsSequence = Sequence([shared])
    frames = []
    for k in (2, 0, 3, 1):  # frames stored out of order
        f = Dataset()
        f.PlanePositionSequence = Sequence([Dataset()])
        f.PlanePositionSequence[0].ImagePositionPatient = [k * 1.25, 0, 0]
        frames.append(f)
    ds.PerFrameFunctionalGroupsSequence = Sequence(frames)
    buf = io.BytesIO()
    ds.save_as(buf, enforce_file_format=True)
    loaded = load(tmp_path, {"x": buf.getvalue()}, name="enhanced.dcm")
    assert loaded.spacing == pytest.approx([0.6, 0.8, 1.25])
    # the normal is (0,1,0) x (0,0,-1) = -x, so k runs from the largest x down: frames at x =
    # 3, 2, 1, 0 (x 1.25)
    assert np.array_equal(loaded.data, vol[[2, 0, 3, 1]])
    assert loaded.origin == pytest.approx([-3.75, 0, 0])  # LPS x = 3.75 -> RAS
    assert np.allclose(loaded.direction, [[0, 0, 1], [-1, 0, 0], [0, -1, 0]])


def test_single_slice_dcm_is_refused(tmp_path):
    data = dicom_slice(np.zeros((4, 4), np.uint16), (0, 0, 0), (1, 0, 0, 0, 1, 0))
    with pytest.raises(Exception, match="single image"):
        load(tmp_path, {"x": data}, name="one.dcm")


def test_temporal_positions_are_frames(tmp_path):
    """A dynamic series (one file per slice and time point, TemporalPositionIdentifier 1..T) is 4-D."""
    import pydicom

    vols = [asymmetric_volume((4, 5, 6), np.uint16, seed=t) for t in range(3)]
    files = {}
    for t, vol in enumerate(vols):
        for name, data in dicom_series(vol, dz=2.0, orientation=(1, 0, 0, 0, 1, 0)).items():
            ds = pydicom.dcmread(io.BytesIO(data))
            ds.TemporalPositionIdentifier = t + 1
            ds.NumberOfTemporalPositions = 3
            ds.TriggerTime = f"{250.0 * t:g}"
            buf = io.BytesIO()
            ds.save_as(buf, enforce_file_format=True)
            files[f"{name}-t{t}"] = buf.getvalue()
    shuffled = dict(sorted(files.items(), key=lambda kv: kv[0][::-1]))  # time points interleaved
    loaded = load(tmp_path, shuffled)
    assert loaded.data.shape == (3, 4, 5, 6)
    for t, vol in enumerate(vols):
        assert np.array_equal(loaded.data[t], vol)
    assert loaded.frame_interval_s == pytest.approx(0.25)
    assert loaded.spacing == pytest.approx([0.6, 0.8, 2.0])
    # without the identifier, slices at one position are refused, naming what would make them frames
    plain = {**dicom_series(vols[0], dz=2.0),
             **{f"b/{k}": v for k, v in dicom_series(vols[1], dz=2.0).items()}}
    with pytest.raises(Exception, match="TemporalPositionIdentifier"):
        load(tmp_path, plain)
