"""Raw bytes (.raw): samples with i fastest, described by the fields `dims` ([nx, ny, nz]), `dtype` and
`byte_order` (`little`, the default, or `big`), with geometry from `spacing`, `origin`, `direction`.

The file must hold exactly nx*ny*nz samples: fewer is a truncated file (400), more means the fields do not
describe it (a header of its own, another dtype), also 400, with the sizes in the message.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from server.errors import BadRequest, InvalidRequest
from server.volumes.readers import Loaded, register
from server.volumes.readers.blocks import read_exact
from server.volumes.readers.fields import check_claim, geometry_fields, json_field, stored_itemsize

RAW_DTYPES = {
    "uint8": "u1", "int8": "i1", "uint16": "u2", "int16": "i2", "uint32": "u4", "int32": "i4",
    "float32": "f4", "float64": "f8",
    # common aliases
    "uchar": "u1", "char": "i1", "ushort": "u2", "short": "i2", "uint": "u4", "int": "i4",
    "float": "f4", "double": "f8",
}  # fmt: skip


def parse_dtype(fields: dict[str, str]) -> np.dtype:
    name = (fields.get("dtype") or "").strip().lower()
    if not name:
        raise InvalidRequest(f"a .raw upload needs the field dtype, one of {', '.join(RAW_DTYPES)}")
    if name not in RAW_DTYPES:
        raise InvalidRequest(f"dtype must be one of {', '.join(RAW_DTYPES)}; got {name[:40]!r}")
    order = (fields.get("byte_order") or "little").strip().lower()
    if order not in ("little", "big"):
        raise InvalidRequest(f"byte_order must be little or big; got {order[:40]!r}")
    return np.dtype(("<" if order == "little" else ">") + RAW_DTYPES[name])


def parse_dims(fields: dict[str, str]) -> list[int]:
    dims = json_field(fields, "dims")
    ok = isinstance(dims, list) and len(dims) == 3 and all(isinstance(d, int) and d >= 1 for d in dims)
    if not ok:
        raise InvalidRequest(
            f"a .raw upload needs the field dims: JSON [nx, ny, nz] of positive integers; got {dims!r:.60}"
        )
    return dims


@register(".raw")
def read_raw(path: Path, fields: dict[str, str], max_bytes: int | None) -> Loaded:
    dims = parse_dims(fields)
    dtype = parse_dtype(fields)
    spacing, origin, direction = geometry_fields(fields)
    count = int(np.prod(dims, dtype=np.int64))
    check_claim(count, stored_itemsize(dtype), max_bytes, f"raw file (dims {dims}, {dtype.name})")
    expected = count * dtype.itemsize
    size = path.stat().st_size
    if size > expected:
        raise BadRequest(
            f"the raw file has {size} bytes but dims {dims} of {dtype.name} need {expected}; check dims and "
            f"dtype (a file with a header of its own needs its own format)"
        )
    with open(path, "rb") as fh:
        buf = read_exact(fh, expected, f"raw file (dims {dims}, {dtype.name})")
    nx, ny, nz = dims
    return Loaded(np.frombuffer(buf, dtype=dtype).reshape(nz, ny, nx), spacing, origin, direction)
