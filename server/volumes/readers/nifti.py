"""NIfTI-1/2 (.nii, .nii.gz) through nibabel.

The index -> world affine is chosen as the NIfTI standard says: the sform when sform_code > 0, else the
qform when qform_code > 0, else (method 1, Analyze compatibility) pixdim along identity axes from origin 0.
Its world is RAS+, the contract's frame, so no sign change is needed; a sheared affine is refused. Spatial
units in metres or micrometres (xyzt_units) are converted to millimetres. scl_slope/scl_inter scaling is
applied (scaled data becomes float32); a slope of 0 or NaN means unscaled, as the standard says.
A 4-D file keeps the volume `index` names, or every frame without it (the fourth dimension; its pixdim
in the header's time unit is the frame interval); 5-D and more are refused. The header's claimed size is
checked before any data is read; a truncated file is a 400.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from server.errors import BadRequest, InvalidRequest
from server.volumes.readers import Loaded, register
from server.volumes.readers.fields import (
    affine_to_geometry,
    check_claim,
    interval_seconds,
    pick_index,
    stored_itemsize,
)

UNIT_TO_MM = {"meter": 1000.0, "mm": 1.0, "micron": 1e-3, "unknown": 1.0}


def choose_affine(header) -> tuple[np.ndarray, str]:
    """(4x4 affine, which one): sform if sform_code > 0, else qform if qform_code > 0, else pixdim."""
    if int(header["sform_code"]) > 0:
        return np.asarray(header.get_sform(), dtype=np.float64), "sform"
    if int(header["qform_code"]) > 0:
        return np.asarray(header.get_qform(), dtype=np.float64), "qform"
    zooms = [float(z) if np.isfinite(z) and z > 0 else 1.0 for z in header["pixdim"][1:4]]
    return np.diag([*zooms, 1.0]), "pixdim"


@register(".nii", ".nii.gz")
def read_nifti(path: Path, fields: dict[str, str], max_bytes: int | None) -> Loaded:
    import nibabel as nib

    try:
        img = nib.load(str(path))
    except Exception as exc:  # nibabel raises many types for bad headers
        raise BadRequest(f"not a readable NIfTI file: {exc}") from None
    if not isinstance(img, (nib.Nifti1Image, nib.Nifti2Image)):
        raise BadRequest(f"not a NIfTI file (nibabel reads it as {type(img).__name__})")
    shape = img.shape
    if len(shape) not in (3, 4):
        raise InvalidRequest(f"the NIfTI file must be 3-D or 4-D; it has shape {list(shape)}")
    frames = shape[3] if len(shape) == 4 else 1
    index = pick_index(fields, frames, "NIfTI file")
    kept = frames if index is None else 1
    scaled = img.dataobj.slope != 1 or img.dataobj.inter != 0
    on_disk = img.get_data_dtype()
    check_claim(int(np.prod(shape[:3])) * kept, 4 if scaled else stored_itemsize(on_disk), max_bytes,
                "NIfTI header")  # fmt: skip
    try:
        arr = np.asanyarray(img.dataobj[..., index] if len(shape) == 4 and index is not None else img.dataobj)
    except Exception as exc:
        raise BadRequest(
            f"the NIfTI data could not be read (the file is truncated or damaged): {exc}"
        ) from None
    if scaled or arr.dtype == np.float64:
        arr = arr.astype(np.float32)

    affine, which = choose_affine(img.header)
    units = img.header.get_xyzt_units()[0]
    scale = UNIT_TO_MM.get(units, 1.0)
    spacing, direction = affine_to_geometry(affine[:3, :3] * scale, f"NIfTI {which} affine")
    interval = None
    if arr.ndim == 4:
        interval = interval_seconds(img.header["pixdim"][4], img.header.get_xyzt_units()[1])
    # nibabel's array is indexed (i, j, k[, t]); the contract's is ([t,] k, j, i)
    arr = np.transpose(arr, (3, 2, 1, 0) if arr.ndim == 4 else (2, 1, 0))
    return Loaded(arr, spacing, (affine[:3, 3] * scale).tolist(), direction, frame_interval_s=interval)
