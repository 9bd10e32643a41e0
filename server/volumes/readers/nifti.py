"""NIfTI-1/2 (.nii, .nii.gz) through nibabel.

nibabel's affine maps voxel (i, j, k) to RAS+ millimetres, the contract's world frame, so no sign change is
needed. The affine (sform, else qform, as nibabel chooses) is split into origin, spacing and direction;
a sheared affine is refused. scl_slope/scl_inter scaling is applied by nibabel (scaled data -> float32).
A 4-D file needs the `index` field.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from server.errors import BadRequest, InvalidRequest, VolumeTooLarge
from server.volumes.readers import Loaded, register
from server.volumes.readers.fields import affine_to_geometry, int_field


@register(".nii", ".nii.gz")
def read_nifti(path: Path, fields: dict[str, str], max_bytes: int | None) -> Loaded:
    import nibabel as nib

    try:
        img = nib.load(str(path))
    except Exception as exc:  # nibabel raises many types for bad headers
        raise BadRequest(f"not a readable NIfTI file: {exc}") from None
    shape = img.shape
    index = int_field(fields, "index")
    if len(shape) == 4 and shape[3] == 1 and index is None:
        index = 0
    if len(shape) == 4:
        if index is None:
            raise InvalidRequest(f"the NIfTI file is 4-D with {shape[3]} volumes; give the field index in [0, {shape[3] - 1}]")
        if not 0 <= index < shape[3]:
            raise InvalidRequest(f"index must be in [0, {shape[3] - 1}]; got {index}")
    elif len(shape) != 3:
        raise InvalidRequest(f"the NIfTI file must be 3-D (or 4-D with index); it has shape {list(shape)}")
    itemsize = 4 if img.dataobj.slope != 1 or img.dataobj.inter != 0 else img.get_data_dtype().itemsize
    claimed = int(np.prod(shape[:3])) * itemsize
    if max_bytes is not None and claimed > max_bytes:
        raise VolumeTooLarge(f"the NIfTI file holds {claimed} bytes of data, over the limit of {max_bytes} bytes")
    try:
        arr = np.asanyarray(img.dataobj[..., index] if len(shape) == 4 else img.dataobj)
    except Exception as exc:
        raise BadRequest(f"the NIfTI data could not be read (truncated file?): {exc}") from None
    if arr.dtype == np.float64:
        arr = arr.astype(np.float32)
    affine = np.asarray(img.affine, dtype=np.float64)
    spacing, direction = affine_to_geometry(affine[:3, :3], "NIfTI affine")
    # nibabel's array is indexed (i, j, k); the contract's is (k, j, i)
    return Loaded(np.transpose(arr, (2, 1, 0)), spacing, affine[:3, 3].tolist(), direction)
