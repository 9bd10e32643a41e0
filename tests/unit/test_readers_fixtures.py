"""Writers of test files in each format, with the field's own libraries, shared by the reader tests.

(The module name follows the test-file pattern only so that it sits among the reader tests; it holds no
tests of its own.) Every writer returns bytes, or writes under a given folder, so a test decides how the
file reaches the reader (directly, or over HTTP).
"""

from __future__ import annotations

import io
import zipfile

import numpy as np

LPS_TO_RAS = np.diag([-1.0, -1.0, 1.0])


def zip_bytes(members: dict[str, bytes], method: int = zipfile.ZIP_DEFLATED) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", method) as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    return buf.getvalue()


def dicom_slice(
    pixels: np.ndarray,
    position,
    orientation,
    pixel_spacing=(0.8, 0.6),
    slope: float = 1.0,
    intercept: float = 0.0,
    series_uid: str = "1.2.826.0.1.3680043.8.498.1",
    instance: int = 1,
    bits_stored: int | None = None,
    syntax=None,
    description: str = "test series",
) -> bytes:
    """One CT slice (pixels: rows x columns, uint16 or int16) as a DICOM Part 10 file."""
    import pydicom
    from pydicom.dataset import Dataset, FileMetaDataset
    from pydicom.uid import CTImageStorage, ExplicitVRLittleEndian, generate_uid

    meta = FileMetaDataset()
    meta.MediaStorageSOPClassUID = CTImageStorage
    meta.MediaStorageSOPInstanceUID = generate_uid()
    meta.TransferSyntaxUID = ExplicitVRLittleEndian
    ds = Dataset()
    ds.file_meta = meta
    ds.SOPClassUID = CTImageStorage
    ds.SOPInstanceUID = meta.MediaStorageSOPInstanceUID
    ds.Modality = "CT"
    ds.SeriesInstanceUID = series_uid
    ds.StudyInstanceUID = "1.2.826.0.1.3680043.8.498.2"
    ds.SeriesNumber = 1 if series_uid.endswith("1") else 2
    ds.SeriesDescription = description
    ds.InstanceNumber = instance
    ds.PatientName = "Test^Phantom"
    ds.Rows, ds.Columns = pixels.shape
    ds.SamplesPerPixel = 1
    ds.PhotometricInterpretation = "MONOCHROME2"
    ds.BitsAllocated = 16
    ds.BitsStored = bits_stored or 16
    ds.HighBit = ds.BitsStored - 1
    ds.PixelRepresentation = 1 if pixels.dtype.kind == "i" else 0
    ds.ImagePositionPatient = [f"{v:.6f}" for v in position]
    ds.ImageOrientationPatient = [f"{v:.6f}" for v in orientation]
    ds.PixelSpacing = [f"{v:g}" for v in pixel_spacing]
    ds.SliceThickness = "5"  # deliberately wrong: spacing must come from the positions
    if slope != 1 or intercept != 0:
        ds.RescaleSlope = f"{slope:g}"
        ds.RescaleIntercept = f"{intercept:g}"
        ds.RescaleType = "HU"
    ds.PixelData = np.ascontiguousarray(pixels, dtype=pixels.dtype.newbyteorder("<")).tobytes()
    if syntax is not None:
        ds.compress(syntax)
    buf = io.BytesIO()
    pydicom.dcmwrite(buf, ds, enforce_file_format=True)
    return buf.getvalue()


def dicom_series(
    volume: np.ndarray,
    origin=(10.0, -20.0, 30.0),
    orientation=(1, 0, 0, 0, 1, 0),
    dz: float = 2.5,
    positions=None,
    shuffle: bool = True,
    **kw,
) -> dict[str, bytes]:
    """Slices of `volume` (nz, rows, cols) at origin + k dz n (LPS); file names in a scrambled order."""
    ori = np.asarray(orientation, dtype=np.float64)
    normal = np.cross(ori[:3], ori[3:])
    if positions is None:
        positions = [np.asarray(origin) + k * dz * normal for k in range(volume.shape[0])]
    files = {}
    order = np.random.default_rng(7).permutation(len(positions)) if shuffle else range(len(positions))
    for n, k in enumerate(order):
        files[f"series/IM{n:04d}"] = dicom_slice(volume[k], positions[k], ori, instance=n + 1, **kw)
    return files


def expected_dicom_world(ijk, origin, orientation, pixel_spacing, dz_vector) -> np.ndarray:
    """RAS world point of sample (i, j, k) straight from the DICOM attributes (PS3.3 C.7.6.2.1.1)."""
    ori = np.asarray(orientation, dtype=np.float64)
    i, j, k = ijk
    lps = (
        np.asarray(origin)
        + i * pixel_spacing[1] * ori[:3]
        + j * pixel_spacing[0] * ori[3:]
        + k * np.asarray(dz_vector)
    )
    return LPS_TO_RAS @ lps


def oblique_orientation(deg_a: float = 30.0, deg_b: float = 20.0) -> np.ndarray:
    """Row and column cosines of a plane rotated about z then x (not axis-aligned)."""
    a, b = np.radians(deg_a), np.radians(deg_b)
    rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    rx = np.array([[1, 0, 0], [0, np.cos(b), -np.sin(b)], [0, np.sin(b), np.cos(b)]])
    r = rx @ rz
    return np.concatenate([r[:, 0], r[:, 1]])


def png_bytes(arr: np.ndarray, fmt: str = "PNG", **kw) -> bytes:
    from PIL import Image

    img = Image.fromarray(arr)
    buf = io.BytesIO()
    img.save(buf, fmt, **kw)
    return buf.getvalue()


def asymmetric_volume(shape=(6, 7, 9), dtype=np.int16, seed: int = 3) -> np.ndarray:
    """An asymmetric (nz, ny, nx) volume: every sample different, so a flipped axis cannot pass."""
    rng = np.random.default_rng(seed)
    base = np.arange(np.prod(shape)).reshape(shape) * 7 % 1000
    return (base + rng.integers(0, 5, size=shape)).astype(dtype)
