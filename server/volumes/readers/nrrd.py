"""NRRD (.nrrd; .nhdr + data file in a .zip): pynrrd parses the header, the data block is read here.

The data is read by blocks.py rather than pynrrd's read_data for two reasons: pynrrd inflates a gzip block
to its end whatever the header claims (a decompression bomb), and it opens a detached `data file` at any
path the header names. Here a `data file` is looked up only among the uploaded .zip's members; a single
.nrrd naming one is refused. Encodings: raw, gzip, bzip2, ascii; `line skip` / `byte skip` honoured
(byte skip -1 for raw data only).

Geometry comes from `space directions` (one vector per axis) and `space origin`; without them from
`spacings` (identity axes, origin 0). Spaces: right-anterior-superior (RAS, as is), left-posterior-superior
and scanner-xyz (LPS: x and y change sign), left-anterior-superior (x changes sign), 3D-right-handed (taken
as RAS). A 4-D file (one axis without a space direction) keeps the volume `index` names along that axis;
without `index` it keeps every frame, which needs that axis's kind to be `time` or `list` (or none given);
other kinds (vector, RGB-color, ...) are not frames and are 422. The time axis's `spacings` in its
`units` (s, ms) is the frame interval.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from server.errors import BadRequest, InvalidRequest
from server.volumes.readers import Loaded, register
from server.volumes.readers.blocks import read_block
from server.volumes.readers.fields import (
    affine_to_geometry,
    check_claim,
    interval_seconds,
    pick_index,
    stored_itemsize,
)

FRAME_KINDS = ("time", "list", "none", "???", "")  # a 4th axis of these kinds holds frames

SPACE_FLIPS = {
    "right-anterior-superior": (1, 1), "ras": (1, 1), "3d-right-handed": (1, 1),
    "left-posterior-superior": (-1, -1), "lps": (-1, -1), "scanner-xyz": (-1, -1),
    "left-anterior-superior": (-1, 1), "las": (-1, 1),
}  # fmt: skip
NRRD_TYPES = {
    "u1": ("uchar", "unsigned char", "uint8", "uint8_t"),
    "i1": ("signed char", "int8", "int8_t", "char"),
    "u2": ("ushort", "unsigned short", "unsigned short int", "uint16", "uint16_t"),
    "i2": ("short", "short int", "signed short", "signed short int", "int16", "int16_t"),
    "u4": ("uint", "unsigned int", "uint32", "uint32_t"),
    "i4": ("int", "signed int", "int32", "int32_t"),
    "f4": ("float",),
    "f8": ("double",),
}
TYPE_OF = {name: code for code, names in NRRD_TYPES.items() for name in names}
ENCODINGS = {"raw": "raw", "gzip": "gzip", "gz": "gzip", "bzip2": "bzip2", "bz2": "bzip2",
             "ascii": "ascii", "text": "ascii", "txt": "ascii"}  # fmt: skip
MAX_HEADER = 1 << 20


def split_header(fh) -> tuple[dict, int]:
    """pynrrd's header dict, and the byte offset of the data (just past the blank line that ends it)."""
    import nrrd

    head = fh.read(MAX_HEADER)
    lines, pos = [], 0
    while True:
        end = head.find(b"\n", pos)
        if end < 0:
            if pos < len(head) and len(head) < MAX_HEADER:  # a detached header may end without a blank line
                lines.append(head[pos:].decode("latin-1"))
                pos = len(head)
            break
        line = head[pos:end].decode("latin-1").rstrip("\r")
        pos = end + 1
        if not line:
            break
        lines.append(line)
    if not lines or not lines[0].startswith("NRRD"):
        raise BadRequest("not a NRRD file: it does not start with the NRRD magic line")
    try:
        return nrrd.read_header(lines), pos
    except Exception as exc:
        raise BadRequest(f"not a readable NRRD header: {exc}") from None


def read_nrrd_file(fh, fields: dict[str, str], max_bytes: int | None, data_file=None) -> Loaded:
    """Read a NRRD from `fh`; `data_file(name) -> bytes` resolves a detached data file (zip members only)."""
    header, data_start = split_header(fh)
    sizes = [int(s) for s in header.get("sizes", [])]
    code = TYPE_OF.get(str(header.get("type", "")).strip().lower())
    if code is None:
        raise InvalidRequest(
            f"NRRD type {header.get('type')!r} is not supported (int64 and block types are not)"
        )
    endian = str(header.get("endian", "little")).lower()
    dtype = np.dtype(("<" if endian == "little" else ">") + code)
    encoding = ENCODINGS.get(str(header.get("encoding", "")).lower())
    if encoding is None:
        raise BadRequest(
            f"NRRD encoding {header.get('encoding')!r} is not supported; use raw, gzip, bzip2 or ascii"
        )

    dirs = header.get("space directions")
    if dirs is not None:
        dirs = np.asarray(dirs, dtype=np.float64)
        spatial = [a for a in range(len(sizes)) if np.all(np.isfinite(dirs[a]))]
    else:
        spatial = list(range(len(sizes)))[:3] if len(sizes) == 3 else []
    interval = None
    if len(sizes) == 4 and len(spatial) == 3:
        extra = next(a for a in range(4) if a not in spatial)
        index = pick_index(fields, sizes[extra], "NRRD file")
        kinds = [str(k).strip().lower() for k in header.get("kinds", [])]
        kind = kinds[extra] if len(kinds) == 4 else ""
        if index is None and kind not in FRAME_KINDS:
            raise InvalidRequest(
                f"the NRRD file's 4th axis (axis {extra}) is of kind {kind!r}, not time or list: its "
                f"{sizes[extra]} entries are not frames; give the field index in [0, {sizes[extra] - 1}] to "
                "keep one of them"
            )
        if index is None and kind == "time":
            spacings, units = header.get("spacings"), header.get("units")
            interval = interval_seconds(
                spacings[extra] if spacings is not None and len(spacings) == 4 else None,
                units[extra] if units is not None and len(units) == 4 else None)  # fmt: skip
    elif len(sizes) == 3:
        extra, index = None, 0
    else:
        raise InvalidRequest(
            f"the NRRD file must be 3-D (or 4-D, frames along a non-spatial axis); it has sizes {sizes}"
        )
    count = int(np.prod(sizes, dtype=np.int64))
    kept = sizes if extra is None or index is None else [sizes[a] for a in spatial[:3]]
    check_claim(int(np.prod(kept)), stored_itemsize(dtype), max_bytes, f"NRRD header (sizes {sizes})")
    if extra is not None:
        check_claim(
            count,
            dtype.itemsize,
            4 * max_bytes if max_bytes else None,
            f"4-D NRRD file (sizes {sizes}, all volumes)",
        )

    name = header.get("data file", header.get("datafile"))
    if name is not None:
        if data_file is None:
            raise BadRequest(f"the NRRD header names a separate data file ({str(name)[:80]!r}); upload the "
                             "header and its data file together (two file parts in one POST, or one .zip "
                             "holding both)")  # fmt: skip
        if str(name).upper().startswith("LIST") or " " in str(name).strip():
            raise BadRequest("NRRD headers that spread the data over several files are not supported")
        fh, data_start = io.BytesIO(data_file(str(name))), 0
    fh.seek(data_start)
    for _ in range(int(header.get("line skip", header.get("lineskip", 0)))):
        fh.readline()
    skip = int(header.get("byte skip", header.get("byteskip", 0)))
    what = "NRRD data"
    if encoding == "ascii":
        text = fh.read().split()
        if len(text) < count:
            raise BadRequest(f"the NRRD text data is truncated: {len(text)} of {count} values")
        flat = np.asarray(text[:count], dtype=np.float64).astype(dtype.newbyteorder("="))
    elif skip == -1:
        if encoding != "raw":
            raise BadRequest("NRRD byte skip -1 is supported for raw data only")
        fh.seek(0, io.SEEK_END)
        if fh.tell() < count * dtype.itemsize:
            raise BadRequest(
                f"the NRRD data is truncated: {count * dtype.itemsize} bytes claimed, {fh.tell()} held"
            )
        fh.seek(-count * dtype.itemsize, io.SEEK_END)
        flat = read_block(fh, dtype, count, "raw", what)
    else:
        flat = read_block(fh, dtype, count, encoding, what, skip=skip)
    data = flat.reshape(sizes[::-1])  # NRRD's first axis is the fastest: C order reverses
    if extra is not None and index is not None:
        data = np.take(data, index, axis=len(sizes) - 1 - extra)
    elif extra is not None:  # every frame: the frame axis first, (frames, nz, ny, nx)
        data = np.moveaxis(data, len(sizes) - 1 - extra, 0)

    space = str(header.get("space", "")).lower()
    if dirs is not None:
        m = dirs[spatial].T  # rows in the header are axes; columns of M are axes
        if m.shape != (3, 3):
            raise InvalidRequest(
                f"the NRRD space directions must be 3 vectors of 3 numbers; got {dirs.tolist()}"
            )
        spacing, direction = affine_to_geometry(m, "NRRD space directions")
        origin = np.asarray(header.get("space origin", [0, 0, 0]), dtype=np.float64)
    else:
        raw = header.get("spacings")
        spacing = [1.0, 1.0, 1.0] if raw is None else [float(s) if np.isfinite(s) else 1.0 for s in raw][:3]
        direction, origin = np.eye(3).tolist(), np.zeros(3)
    if space and space not in SPACE_FLIPS:
        raise InvalidRequest(f"NRRD space {space!r} is not supported; use one of {', '.join(SPACE_FLIPS)}")
    flip = np.diag([*SPACE_FLIPS.get(space, (1, 1)), 1.0])
    if not np.all(np.isfinite(origin)):
        origin = np.zeros(3)
    return Loaded(data, spacing, (flip @ origin).tolist(), (flip @ np.asarray(direction)).tolist(),
                  frame_interval_s=interval)


@register(".nrrd", ".nhdr")
def read_nrrd(path: Path, fields: dict[str, str], max_bytes: int | None) -> Loaded:
    with open(path, "rb") as fh:
        return read_nrrd_file(fh, fields, max_bytes)
