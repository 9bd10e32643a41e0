"""MetaImage (ITK's .mha, or .mhd + data file in a .zip): a small `Key = Value` text header, then data.

Conventions of the format, as ITK/MetaIO write it:
- the world is LPS; x and y change sign on the way to RAS.
- `TransformMatrix` (alias `Orientation`, `Rotation`) lists one axis at a time: its consecutive triples
  are the world directions of i, j, k, so they are the COLUMNS of D (D = reshape(3, 3).T).
- `Offset` (alias `Position`, `Origin`) is the world position of sample (0, 0, 0); `ElementSpacing` the
  distance between samples (`ElementSize` is the extent of one sample, used only when spacing is absent).
- `ElementDataFile` is the last key: `LOCAL` means the data follows the header's last line; otherwise it
  names a file beside the header (looked up inside the uploaded .zip only). `LIST` and file patterns are not
  supported. `HeaderSize` skips bytes in the data file (-1: the data is the file's last bytes).
- `CompressedData = True` is a zlib (or gzip) stream; `BinaryDataByteOrderMSB` / `ElementByteOrderMSB`
  say big-endian. `NDims = 4`: the 4th axis (the slowest) holds frames; `index` keeps one, else every
  frame is kept (MetaImage names no time unit, so the frame interval is unknown). Multi-channel data
  (`ElementNumberOfChannels` > 1) needs `component`.
- `AnatomicalOrientation` is informative only (ITK ignores it too): geometry comes from the matrix.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from server.errors import BadRequest, InvalidRequest
from server.volumes.readers import Loaded, register
from server.volumes.readers.blocks import read_block
from server.volumes.readers.fields import check_claim, int_field, lps_to_ras, pick_index, stored_itemsize

ELEMENT_TYPES = {
    "MET_UCHAR": "u1", "MET_CHAR": "i1", "MET_USHORT": "u2", "MET_SHORT": "i2", "MET_UINT": "u4",
    "MET_INT": "i4", "MET_ULONG": "u4", "MET_LONG": "i4", "MET_FLOAT": "f4", "MET_DOUBLE": "f8",
}  # fmt: skip
ALIASES = {"position": "offset", "origin": "offset", "orientation": "transformmatrix",
           "rotation": "transformmatrix",
           "elementbyteordermsb": "binarydatabyteordermsb"}  # fmt: skip
MAX_HEADER = 1 << 16


def parse_header(head: bytes) -> tuple[dict[str, str], int]:
    """Keys (lower-cased, aliases folded) and the byte offset just past the `ElementDataFile` line."""
    keys: dict[str, str] = {}
    pos = 0
    while pos < len(head):
        end = head.find(b"\n", pos)
        if end < 0:
            break
        line = head[pos:end].decode("latin-1").strip()
        pos = end + 1
        if not line:
            continue
        key, eq, value = line.partition("=")
        if not eq:
            raise BadRequest(f"not a MetaImage header: the line {line[:60]!r} is not `Key = Value`")
        key = key.strip().lower()
        keys[ALIASES.get(key, key)] = value.strip()
        if key == "elementdatafile":
            return keys, pos
    raise BadRequest(
        f"not a MetaImage header: no ElementDataFile line in the first {MAX_HEADER} bytes"
        if len(head) >= MAX_HEADER
        else "not a MetaImage header (or a truncated one): no ElementDataFile line"
    )


def _numbers(keys: dict[str, str], key: str, count: int, default: list[float]) -> np.ndarray:
    raw = keys.get(key)
    if raw is None:
        return np.asarray(default, dtype=np.float64)
    try:
        values = np.asarray([float(v) for v in raw.split()], dtype=np.float64)
    except ValueError:
        raise BadRequest(f"the MetaImage {key} must be numbers; got {raw[:60]!r}") from None
    if values.size != count or not np.all(np.isfinite(values)):
        raise BadRequest(f"the MetaImage {key} must be {count} finite numbers; got {raw[:60]!r}")
    return values


def _int(keys: dict[str, str], key: str, default: int, minimum: int) -> int:
    raw = keys.get(key, "").strip()
    try:
        value = int(raw) if raw else default
    except ValueError:
        value = minimum - 1
    if value < minimum:
        raise BadRequest(f"the MetaImage {key} must be an integer >= {minimum}; got {raw[:40]!r}")
    return value


def _flag(keys: dict[str, str], key: str) -> bool:
    return keys.get(key, "false").strip().lower() in ("true", "1", "yes")


def read_metaimage(
    head_and_data: bytes | io.BufferedIOBase, fields: dict[str, str], max_bytes: int | None, data_file=None
) -> Loaded:
    """Read a MetaImage. `data_file(name) -> bytes` resolves a non-LOCAL ElementDataFile
    (zip members only)."""
    fh = io.BytesIO(head_and_data) if isinstance(head_and_data, (bytes, bytearray)) else head_and_data
    head = fh.read(MAX_HEADER)
    keys, data_start = parse_header(head)
    ndims = int_field({"NDims": keys.get("ndims", "")}, "NDims")
    if ndims not in (3, 4):
        raise InvalidRequest(
            f"the MetaImage has NDims = {keys.get('ndims')}; voxcast reads 3-D (or 4-D with index)"
        )
    try:
        sizes = [int(v) for v in keys.get("dimsize", "").split()]
    except ValueError:
        sizes = []
    if len(sizes) != ndims or min(sizes) < 1:
        raise BadRequest(
            f"the MetaImage DimSize must be {ndims} positive integers; got {keys.get('dimsize')!r}"
        )
    etype = keys.get("elementtype", "").upper()
    if etype not in ELEMENT_TYPES:
        raise InvalidRequest(
            f"the MetaImage ElementType {etype!r} is not supported; use one of {', '.join(ELEMENT_TYPES)}"
        )
    dtype = np.dtype((">" if _flag(keys, "binarydatabyteordermsb") else "<") + ELEMENT_TYPES[etype])
    channels = _int(keys, "elementnumberofchannels", 1, minimum=1)

    count = int(np.prod(sizes, dtype=np.int64)) * channels
    volumes = sizes[3] if ndims == 4 else 1
    index = pick_index(fields, volumes, "MetaImage")
    kept = volumes if index is None else 1
    check_claim(count // volumes // channels * kept, stored_itemsize(dtype), max_bytes, "MetaImage header")

    name = keys["elementdatafile"]
    if name.upper() == "LOCAL":
        fh.seek(data_start)
        data_fh = fh
    elif name.upper().startswith("LIST") or "%" in name:
        raise BadRequest("MetaImage files that list their slices in several data files are not supported")
    elif data_file is None:
        raise BadRequest(
            f"the MetaImage header names a separate data file ({name!r}); upload the header and that file "
            f"together (two file parts in one POST, or one .zip holding both), or as a single .mha with "
            f"ElementDataFile = LOCAL"
        )
    else:
        data_fh = io.BytesIO(data_file(name))
    compressed = _flag(keys, "compresseddata")
    header_size = _int(keys, "headersize", 0, minimum=-1)
    if header_size == -1 and not compressed:
        data_fh.seek(-count * dtype.itemsize, io.SEEK_END)
    elif header_size > 0:
        data_fh.seek(header_size, io.SEEK_CUR)
    # only the chosen volume of a 4-D file is kept (the volumes before it are skipped, not held)
    per_volume = count // volumes
    flat = read_block(
        data_fh,
        dtype,
        per_volume * kept,
        "zlib" if compressed else "raw",
        "MetaImage data",
        skip=(index or 0) * per_volume * dtype.itemsize,
    )
    # C order: slowest axis first (frames, when all are kept), channels fastest
    arr = flat.reshape([*([kept] if index is None else []), *sizes[:3][::-1], channels])
    if channels > 1:
        from server.volumes.readers.images import pick_component

        arr = pick_component(arr, fields, "MetaImage")
    else:
        arr = arr[..., 0]

    spacing = _numbers(keys, "elementspacing", ndims, [1.0] * ndims)
    if "elementspacing" not in keys and "elementsize" in keys:
        spacing = _numbers(keys, "elementsize", ndims, [1.0] * ndims)
    offset = _numbers(keys, "offset", ndims, [0.0] * ndims)
    matrix = _numbers(keys, "transformmatrix", ndims * ndims, np.eye(ndims).ravel().tolist())
    direction = matrix.reshape(ndims, ndims).T[:3, :3]  # each triple is one axis: the columns of D
    origin, direction = lps_to_ras(offset[:3], direction)
    return Loaded(arr, spacing[:3].tolist(), origin, direction)


@register(".mha", ".mhd")
def read_mha(path: Path, fields: dict[str, str], max_bytes: int | None) -> Loaded:
    with open(path, "rb") as fh:
        return read_metaimage(fh, fields, max_bytes)
