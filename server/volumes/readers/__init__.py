"""Format readers: an uploaded file (already on disk) -> (array, geometry).

Each reader takes the file's path, its original name and the upload's text fields, and returns a `Loaded`
in the contract's conventions: an array of shape (nz, ny, nx), or (frames, nz, ny, nx) for every frame of a
4-D file uploaded without `index` (any dtype; the model normalises it), and the geometry in the RAS world
frame. Readers of LPS formats convert (x and y change sign). The format follows
from the file name's extension; the table below is the one place that says which reader handles which.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from server.errors import BadRequest, UnsupportedFormat, VolumeTooLarge, VoxcastError

log = logging.getLogger("voxcast.readers")


@dataclass
class Loaded:
    data: np.ndarray
    spacing: object
    origin: object
    direction: object
    name: str | None = None
    is_labels: bool = False  # the format says it is a segmentation (a Slicer .seg.nrrd)
    segments: list[dict] | None = None  # the segments the file names: {"label", "name", "color"}
    frame_interval_s: float | None = None  # seconds between frames of a 4-D file, when the file says


Reader = Callable[[Path, dict[str, str], int | None], Loaded]
_READERS: dict[str, Reader] = {}


def register(*suffixes: str):
    def deco(fn: Reader) -> Reader:
        for s in suffixes:
            _READERS[s] = fn
        return fn

    return deco


def suffix_of(filename: str) -> str:
    """The format suffix of a file name, longest match first (`.nii.gz` before `.gz`)."""
    low = filename.lower()
    for s in sorted(_READERS, key=len, reverse=True):
        if low.endswith(s):
            return s
    return Path(low).suffix


def supported_suffixes() -> list[str]:
    return sorted(_READERS)


def read_volume(path: Path, filename: str, fields: dict[str, str], max_bytes: int | None = None) -> Loaded:
    suffix = suffix_of(filename)
    reader = _READERS.get(suffix)
    if reader is None:
        raise UnsupportedFormat(
            f"cannot read {filename!r}: the format follows from the file name's extension, and "
            f"{suffix or '(none)'} is not one of {', '.join(supported_suffixes())}"
        )
    try:
        return reader(path, fields, max_bytes)
    except VoxcastError:
        raise
    except MemoryError:
        raise VolumeTooLarge(f"{filename!r} needs more memory to read than the server has") from None
    except Exception as exc:
        # Parsers of untrusted bytes fail in many ways (tokenizer, zlib, struct, ...): each one means
        # "this file is not readable as that format", a 400 for the client, and a log line for us.
        log.warning("reader for %s failed on %r: %s", suffix, filename, exc, exc_info=True)
        raise BadRequest(
            f"{filename!r} is not a readable {suffix} file ({type(exc).__name__}: {exc})"[:500]
        ) from None


# Importing the modules registers their readers.
from server.volumes.readers import (  # noqa: E402,F401
    dicom, images, metaimage, nifti, npy, nrrd, raw, segmentation, zipped,
)
