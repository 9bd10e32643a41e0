"""Damaged files: every reader answers a truncated or corrupted file with a 4xx that says so, never a 5xx."""

from __future__ import annotations

import numpy as np
import pytest

from server.errors import VoxcastError
from server.volumes.model import normalize_array, validate_geometry
from server.volumes.readers import read_volume
from tests.unit.test_readers_fixtures import asymmetric_volume, dicom_series, png_bytes, zip_bytes

VOL = asymmetric_volume((4, 6, 5), np.int16)


def samples(tmp_path) -> dict[str, tuple[bytes, dict]]:
    import nibabel as nib
    import nrrd
    import SimpleITK as sitk
    import tifffile

    out = {}
    nib.save(nib.Nifti1Image(VOL.T, np.eye(4)), str(tmp_path / "a.nii.gz"))
    nrrd.write(str(tmp_path / "a.nrrd"), VOL, {"encoding": "gzip", "space": "LPS"}, index_order="C")
    sitk.WriteImage(sitk.GetImageFromArray(VOL), str(tmp_path / "a.mha"), True)
    sitk.WriteImage(sitk.GetImageFromArray(VOL), str(tmp_path / "b.mha"), False)
    tifffile.imwrite(tmp_path / "a.tif", VOL, photometric="minisblack")
    for name in ("a.nii.gz", "a.nrrd", "a.mha", "b.mha", "a.tif"):
        out[name] = ((tmp_path / name).read_bytes(), {})
    out["d.zip"] = (zip_bytes(dicom_series(VOL)), {})
    out["p.zip"] = (zip_bytes({f"{k}.png": png_bytes(VOL[k].astype(np.uint8)) for k in range(4)}), {})
    out["a.raw"] = (VOL.tobytes(), {"dims": "[5, 6, 4]", "dtype": "int16"})
    return out


def load(path, name, fields):
    loaded = read_volume(path, name, fields, 1 << 24)
    validate_geometry(loaded.spacing, loaded.origin, loaded.direction)
    normalize_array(loaded.data, 1 << 24)


@pytest.mark.parametrize("name", ["a.nii.gz", "a.nrrd", "a.mha", "b.mha", "a.tif", "d.zip", "p.zip", "a.raw"])
def test_truncated_and_corrupted_files_are_4xx(tmp_path, name):
    data, fields = samples(tmp_path)[name]
    path = tmp_path / ("up" + name[1:])
    path.write_bytes(data)
    load(path, name, fields)  # the intact file loads
    rng = np.random.default_rng(len(name))
    cuts = sorted({int(c) for c in np.linspace(0, len(data) - 1, 12)} | {len(data) - 1, 10})
    variants = [data[:c] for c in cuts]
    for _ in range(12):
        bad = bytearray(data)
        for pos in rng.integers(0, len(data), size=4):
            bad[pos] ^= int(rng.integers(1, 256))
        variants.append(bytes(bad))
    for v in variants:
        path.write_bytes(v)
        try:
            load(path, name, fields)
        except VoxcastError as exc:
            assert 400 <= exc.status < 500 and exc.message
