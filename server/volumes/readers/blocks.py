"""Bounded reading of a header's binary data block (raw, gzip/zlib, bzip2), shared by NRRD, MetaImage, raw.

The caller has already checked the header's claimed size against the limit; here exactly that many bytes
are read or inflated, never more, so a small file that inflates without end (a decompression bomb) costs
no more memory than the volume it claims to be. Too few bytes is a 400 that says the file is truncated.
"""

from __future__ import annotations

import bz2
import io
import zlib
from typing import BinaryIO

import numpy as np

from server.errors import BadRequest

CHUNK = 1 << 20


def source(data: bytes | BinaryIO) -> BinaryIO:
    return io.BytesIO(data) if isinstance(data, (bytes, bytearray, memoryview)) else data


def read_exact(fh: BinaryIO, nbytes: int, what: str) -> bytearray:
    buf = bytearray(nbytes)
    got = fh.readinto(memoryview(buf))
    if got is None or got < nbytes:
        raise BadRequest(
            f"the {what} is truncated: its header claims {nbytes} bytes of data, the file holds {got or 0}"
        )
    return buf


def inflate(fh: BinaryIO, nbytes: int, codec: str, what: str, skip: int = 0) -> bytearray:
    """Bytes [skip, skip + nbytes) of a compressed stream; codec 'zlib' (zlib or gzip, auto) or 'bzip2'.

    Skipped bytes are inflated and dropped chunk by chunk, so memory stays near `nbytes`; max_length caps
    every step, so the loop ends once the bytes are out, whatever the stream would still give.
    """
    dec = zlib.decompressobj(47) if codec == "zlib" else bz2.BZ2Decompressor()
    out = bytearray()
    to_skip = skip
    chunk = b""
    while len(out) < nbytes and not dec.eof:
        # zlib hands back the input it did not use (unconsumed_tail); bz2 keeps it and is fed b"" to drain
        if codec == "zlib":
            chunk = chunk or fh.read(CHUNK)
        else:
            chunk = fh.read(CHUNK) if dec.needs_input else b""
        if not chunk and (codec == "zlib" or dec.needs_input):
            break
        want = min(to_skip or nbytes - len(out), 16 * CHUNK)
        try:
            piece = dec.decompress(chunk, want)
        except (zlib.error, OSError, EOFError, ValueError) as exc:
            raise BadRequest(f"the {what}'s compressed data is damaged: {exc}") from None
        chunk = dec.unconsumed_tail if codec == "zlib" else b""
        if to_skip:
            to_skip -= len(piece)
        else:
            out += piece
    if len(out) < nbytes:
        raise BadRequest(
            f"the {what} is truncated: its header claims {skip + nbytes} bytes of data, the compressed "
            f"stream holds {skip - to_skip + len(out)}"
        )
    return out


def read_block(
    fh: BinaryIO, dtype: np.dtype, count: int, encoding: str, what: str, skip: int = 0
) -> np.ndarray:
    """`count` samples of `dtype` from `fh` (at its current position), after `skip` decoded bytes."""
    nbytes = int(count) * np.dtype(dtype).itemsize
    if encoding == "raw":
        if skip:
            fh.seek(skip, io.SEEK_CUR)
        buf = read_exact(fh, nbytes, what)
    elif encoding in ("gzip", "zlib"):
        buf = inflate(fh, nbytes, "zlib", what, skip)
    elif encoding == "bzip2":
        buf = inflate(fh, nbytes, "bzip2", what, skip)
    else:
        raise BadRequest(f"the {what} uses the encoding {encoding!r}; supported: raw, gzip, bzip2")
    return np.frombuffer(buf, dtype=dtype, count=count)
