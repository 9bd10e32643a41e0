"""Label volumes (segmentations): which stored volumes can hold labels, and the segments they list.

A label volume is a volume of integer labels, one per sample (0 = unlabelled). The contract lets a Scene's
`labels.volume_id` name any volume of an integer dtype (uint8, int8, uint16, int16) or a float32 volume
whose values are all integers (32-bit integer uploads are stored as float32). An upload with the field
`is_labels=true` is checked against that rule and marked in its metadata (`is_labels`), with `segments`:
the segments its file names (a 3D Slicer `.seg.nrrd`: name and colour from its header), or else one entry
per distinct non-zero label in the data, with no name or colour.
"""

from __future__ import annotations

import numpy as np

from server.errors import InvalidVolume

INTEGER_DTYPES = ("uint8", "int8", "uint16", "int16")
# float32 holds every integer of magnitude <= 2^24 exactly; larger "integers" cannot be told apart
FLOAT32_EXACT_INT = float(1 << 24)
CHUNK = 1 << 22  # samples per pass over a large volume (keeps the temporaries small)


def holds_integers(data: np.ndarray) -> bool:
    """True when every sample is an integer label: an integer dtype, or float32 of integral values."""
    if data.dtype.name in INTEGER_DTYPES:
        return True
    if data.dtype.kind != "f":
        return False
    flat = data.reshape(-1)
    for s in range(0, flat.size, CHUNK):
        part = np.asarray(flat[s:s + CHUNK])
        if not np.all((part == np.floor(part)) & (np.abs(part) <= FLOAT32_EXACT_INT)):
            return False
    return True


def check_label_data(data: np.ndarray) -> None:
    """Raise InvalidVolume unless the stored array can be a label volume (see `holds_integers`)."""
    if not holds_integers(data):
        raise InvalidVolume(
            f"is_labels: a label volume must hold integer labels (uint8, int8, uint16, int16, or float32 "
            f"whose values are all integers of magnitude <= 2^24); this one is {data.dtype.name} with "
            f"non-integer values"
        )


def distinct_labels(data: np.ndarray) -> list[int]:
    """The distinct non-zero labels of a label volume, ascending."""
    flat = data.reshape(-1)
    if data.dtype.name in ("uint8", "uint16"):
        counts = np.zeros(1 << (8 * data.dtype.itemsize), dtype=np.int64)
        for s in range(0, flat.size, CHUNK):
            counts += np.bincount(np.asarray(flat[s:s + CHUNK]), minlength=counts.size)
        found = np.flatnonzero(counts)
    else:
        found = np.unique(np.concatenate([np.unique(flat[s:s + CHUNK]) for s in range(0, flat.size, CHUNK)]))
    return [int(v) for v in found if v != 0]


def segments_of(data: np.ndarray, named: list[dict] | None) -> list[dict]:
    """The metadata's `segments`: the file's own list when it has one, else one entry per distinct label."""
    if named is not None:
        return named
    return [{"label": v, "name": None, "color": None} for v in distinct_labels(data)]


_INTEGRAL: dict[tuple[str, str], bool] = {}  # (id, checksum) -> holds_integers; stored data never changes
_INTEGRAL_MAX = 256


def holds_integers_cached(volume) -> bool:
    """`holds_integers` of a stored volume, computed once per volume (a float32 scan is not free)."""
    if volume.is_labels or volume.data.dtype.name in INTEGER_DTYPES:
        return True
    key = (volume.id, volume.checksum)
    if key not in _INTEGRAL:
        if len(_INTEGRAL) >= _INTEGRAL_MAX:
            _INTEGRAL.pop(next(iter(_INTEGRAL)))
        _INTEGRAL[key] = holds_integers(volume.series if volume.series is not None else volume.data)
    return _INTEGRAL[key]
