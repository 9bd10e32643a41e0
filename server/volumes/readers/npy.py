"""NumPy .npy: shape (nz, ny, nx), or (frames, nz, ny, nx) for a 4-D series; geometry from the form fields.

Big-endian and Fortran order accepted. A 4-D array keeps the frame `index` names, else every frame.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from server.errors import BadRequest, VolumeTooLarge
from server.volumes.readers import Loaded, register
from server.volumes.readers.fields import geometry_fields, pick_index


@register(".npy")
def read_npy(path: Path, fields: dict[str, str], max_bytes: int | None) -> Loaded:
    spacing, origin, direction = geometry_fields(fields)
    try:
        # mmap: the header's claimed size is checked before anything large is read
        data = np.load(path, mmap_mode="r", allow_pickle=False)
    except ValueError as exc:
        msg = str(exc)
        if "allow_pickle" in msg or "object" in msg:
            raise BadRequest("the .npy file holds Python objects; only numeric arrays are accepted") from None
        raise BadRequest(f"the .npy file is damaged or truncated: {msg}") from None
    except (OSError, EOFError) as exc:
        raise BadRequest(f"the .npy file is damaged or truncated: {exc}") from None
    if max_bytes is not None and data.nbytes > 2 * max_bytes:
        raise VolumeTooLarge(f"the array holds {data.nbytes} bytes, over the limit of {max_bytes} bytes")
    if data.ndim == 4:
        index = pick_index(fields, data.shape[0], ".npy array (frames, nz, ny, nx)")
        if index is not None:
            data = data[index]
    return Loaded(data, spacing, origin, direction)
