"""Format readers: an uploaded file (already on disk) -> (array, geometry).

Each reader takes the file's path, its original name and the upload's text fields, and returns a `Loaded`
in the contract's conventions: an array of shape (nz, ny, nx), or (frames, nz, ny, nx) for every frame of a
4-D file uploaded without `index` (any dtype; the model normalises it), and the geometry in the RAS world
frame. Readers of LPS formats convert (x and y change sign). The format follows
from the file name's extension; the table below is the one place that says which reader handles which.
"""

from __future__ import annotations

import logging
import re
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


def scrub(message: str, path: Path, filename: str) -> str:
    """`message` with the server's path of the upload replaced by the user's file name: parsers (nibabel,
    pydicom, ...) quote the path they opened, and a client must never see the server's directories."""
    for p in {str(path.resolve()), str(path)}:
        message = message.replace(p, filename)
    for d in {str(path.parent.resolve()), str(path.parent)}:
        message = re.sub(re.escape(d) + r"/[^\s'\",)]*", filename, message)
    return message.replace(path.name, filename) if path.name else message


def read_volume(path: Path, filename: str, fields: dict[str, str], max_bytes: int | None = None) -> Loaded:
    """Read the uploaded file at `path`, whose name on the client was `filename`; errors name `filename`."""
    try:
        return _read(path, filename, fields, max_bytes)
    except VoxcastError as exc:
        message = scrub(exc.message, path, filename)
        exc.message = message if filename in message else f"{filename}: {message}"
        exc.args = (exc.message,)
        raise


def read_files(files: list[tuple[Path, str]], fields: dict[str, str], max_bytes: int | None = None) -> Loaded:
    """An upload of one or several files: (server path, the client's file name) each.

    Several files are one DICOM series (a folder sent as several `file` parts), whatever they are named:
    DICOM is recognised by its content, and other files among them (a DICOMDIR, notes) are skipped. A single
    file is read by its extension; one whose extension names no format (scanners often write none) is read
    as DICOM when its content is DICOM.
    """
    headers = [(p, n) for p, n in files if suffix_of(n) in HEADER_SUFFIXES]
    if len(files) > 1 and len(headers) == 1:
        return _read_header_and_data(headers[0], files, fields, max_bytes)
    if len(files) == 1:
        path, filename = files[0]
        if suffix_of(filename) in _READERS and suffix_of(filename) != ".dcm":
            return read_volume(path, filename, fields, max_bytes)
        if suffix_of(filename) != ".dcm" and not dicom.is_dicom(path):
            return read_volume(path, filename, fields, max_bytes)  # refused, naming the extensions
    paths = dict(_unique_names(files))
    try:
        return dicom.read_datasets(lambda name: paths[name].read_bytes(), list(paths), fields, max_bytes)
    except VoxcastError as exc:
        for name, path in paths.items():
            exc.message = scrub(exc.message, path, name)
        if len(paths) == 1 and files[0][1] not in exc.message:
            exc.message = f"{files[0][1]}: {exc.message}"
        exc.args = (exc.message,)
        raise
    except MemoryError:
        raise VolumeTooLarge(
            f"the {len(paths)} DICOM files need more memory to read than the server has") from None
    except Exception as exc:  # as in _read: a parser failing on untrusted bytes is the client's 400
        log.warning("DICOM reader failed on %d files: %s", len(paths), exc, exc_info=True)
        message = (f"the DICOM files ({', '.join(list(paths)[:3])}{', ...' if len(paths) > 3 else ''}) "
                   f"are not readable ({type(exc).__name__}: {exc})")[:500]
        for name, path in paths.items():
            message = scrub(message, path, name)
        raise BadRequest(message) from None


HEADER_SUFFIXES = (".mhd", ".mha", ".nhdr")  # headers that may name a data file beside them


def _read_header_and_data(header: tuple[Path, str], files: list[tuple[Path, str]], fields: dict[str, str],
                          max_bytes: int | None) -> Loaded:
    """A detached header (MetaImage .mhd/.mha, NRRD .nhdr) sent with its data file as separate file parts:
    the data file is looked up by name among the other parts only, never on the server's disk."""
    path, filename = header
    others = {name.lower(): p for name, p in _unique_names(files) if p != path}

    def data_file(wanted: str) -> bytes:
        found = others.get(wanted.replace("\\", "/").rsplit("/", 1)[-1].lower())
        if found is None:
            raise BadRequest(f"the header {filename!r} names the data file {wanted[:80]!r}, which is not "
                             "among the uploaded files "
                             f"({', '.join(n for _, n in files if n != filename)[:200]})")
        return found.read_bytes()

    try:
        with open(path, "rb") as fh:
            if suffix_of(filename) == ".nhdr":
                return nrrd.read_nrrd_file(fh, fields, max_bytes, data_file)
            return metaimage.read_metaimage(fh, fields, max_bytes, data_file)
    except VoxcastError as exc:
        message = scrub(exc.message, path, filename)
        exc.message = message if filename in message else f"{filename}: {message}"
        exc.args = (exc.message,)
        raise
    except MemoryError:
        raise VolumeTooLarge(f"{filename!r} needs more memory to read than the server has") from None
    except Exception as exc:
        log.warning("reader failed on %r and its data file: %s", filename, exc, exc_info=True)
        raise BadRequest(scrub(f"{filename!r} is not readable ({type(exc).__name__}: {exc})"[:500], path,
                               filename)) from None


def _unique_names(files: list[tuple[Path, str]]) -> list[tuple[str, Path]]:
    """(name, path) with the client's names made unique: a folder's subfolders may repeat a name."""
    seen: dict[str, int] = {}
    out = []
    for path, filename in files:
        n = seen[filename] = seen.get(filename, 0) + 1
        out.append((filename if n == 1 else f"{filename} ({n})", path))
    return out


def _read(path: Path, filename: str, fields: dict[str, str], max_bytes: int | None) -> Loaded:
    suffix = suffix_of(filename)
    reader = _READERS.get(suffix)
    if reader is None:
        raise UnsupportedFormat(
            f"cannot read {filename!r}: the format follows from the file name's extension "
            f"({suffix or 'none'} is not one of {', '.join(supported_suffixes())}), or from the content for "
            f"DICOM files, and this is not DICOM"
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
    dicom,
    images,
    metaimage,
    nifti,
    npy,
    nrrd,
    raw,
    segmentation,
    zipped,
)
