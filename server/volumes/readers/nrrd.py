"""NRRD (.nrrd) through pynrrd.

Geometry comes from `space directions` (one vector per axis) and `space origin`; without them from
`spacings`. A space named left-posterior-superior (or scanner-xyz, which is LPS too) is converted to RAS by
negating x and y; right-anterior-superior is taken as is.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from server.errors import BadRequest, InvalidRequest, VolumeTooLarge
from server.volumes.readers import Loaded, register
from server.volumes.readers.fields import affine_to_geometry

LPS_SPACES = {"left-posterior-superior", "lps", "scanner-xyz"}
RAS_SPACES = {"right-anterior-superior", "ras"}
DTYPE_SIZES = {"uint8": 1, "int8": 1, "uint16": 2, "int16": 2, "float": 4, "int32": 4, "uint32": 4, "double": 8}


@register(".nrrd")
def read_nrrd(path: Path, fields: dict[str, str], max_bytes: int | None) -> Loaded:
    import nrrd

    try:
        header = nrrd.read_header(str(path))
    except Exception as exc:
        raise BadRequest(f"not a readable NRRD header: {exc}") from None
    sizes = [int(s) for s in header.get("sizes", [])]
    if len(sizes) != 3:
        raise InvalidRequest(f"the NRRD file must be 3-D; it has sizes {sizes}")
    if max_bytes is not None:
        itemsize = next((v for k, v in DTYPE_SIZES.items() if k in str(header.get("type", ""))), 8)
        if int(np.prod(sizes)) * itemsize > 2 * max_bytes:
            raise VolumeTooLarge(f"the NRRD header claims {sizes} samples, over the limit of {max_bytes} bytes")
    try:
        data, header = nrrd.read(str(path), index_order="C")
    except Exception as exc:
        raise BadRequest(f"the NRRD data could not be read (truncated file?): {exc}") from None

    space = str(header.get("space", "")).lower()
    dirs = header.get("space directions")
    if dirs is not None:
        m = np.asarray(dirs, dtype=np.float64).T  # rows in the header are axes; columns of M are axes
        if m.shape != (3, 3) or not np.all(np.isfinite(m)):
            raise InvalidRequest(f"the NRRD space directions must be 3 vectors of 3 numbers; got {dirs}")
        spacing, direction = affine_to_geometry(m, "NRRD space directions")
        origin = np.asarray(header.get("space origin", [0, 0, 0]), dtype=np.float64)
    else:
        spacing = [float(s) if np.isfinite(s) else 1.0 for s in header.get("spacings", [1, 1, 1])]
        direction = np.eye(3).tolist()
        origin = np.zeros(3)
    direction = np.asarray(direction)
    if space in LPS_SPACES:
        flip = np.diag([-1.0, -1.0, 1.0])
        direction = flip @ direction
        origin = flip @ origin
    elif space and space not in RAS_SPACES:
        raise InvalidRequest(f"NRRD space {space!r} is not supported; use left-posterior-superior or right-anterior-superior")
    return Loaded(data, spacing, np.asarray(origin).tolist(), direction.tolist())
