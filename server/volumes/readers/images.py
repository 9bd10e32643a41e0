"""2-D images as volumes: a .zip of PNG/TIFF/JPEG slices, or one multi-page TIFF (.tif, .tiff).

Layout (docs/api.md, Upload): image columns run along i, rows along j (row 0 is j = 0), slices
along k — slices of a .zip in natural order of their file names (`slice2` before `slice10`), pages of a
TIFF in file order. Geometry comes from the form: `pixel_spacing` (mm, one number or [dx, dy]) or `ppi`
(25.4 / ppi mm), `slice_spacing` (mm), else `spacing`; `origin` and `direction` as for any format.

Samples keep their depth: 8-bit stays uint8, 16-bit uint16, float float32. Colour becomes luminance
(ITU-R BT.601 weights 0.299 R + 0.587 G + 0.114 B, rounded back to the image's integer type; alpha is
dropped) unless `component` picks a channel (r, g, b or its number). PNG and JPEG decode through Pillow,
TIFF through tifffile (Pillow would narrow 16-bit colour to 8 bits; a 16-bit colour PNG is refused for that
reason). Slices of differing sizes are refused; each image's size is checked against the limit before any
pixels are decoded.
"""

from __future__ import annotations

import io
import posixpath
import re
import warnings
from pathlib import Path

import numpy as np

from server.errors import BadRequest, InvalidRequest, VolumeTooLarge
from server.volumes.readers import Loaded, register
from server.volumes.readers.fields import (
    check_claim,
    geometry_fields,
    pick_index,
    planar_spacing,
    stored_itemsize,
)

IMAGE_SUFFIXES = (".png", ".tif", ".tiff", ".jpg", ".jpeg")
LUMA = np.array([0.299, 0.587, 0.114])
COMPONENTS = {"r": 0, "g": 1, "b": 2, "red": 0, "green": 1, "blue": 2}


def natural_key(name: str) -> list:
    """Sort key that orders embedded numbers by value: img2 < img10."""
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", name)]


def pick_component(arr: np.ndarray, fields: dict[str, str], what: str) -> np.ndarray:
    """(..., C) -> (...): the `component` field's channel, else luminance (C >= 3) or the first channel."""
    channels = arr.shape[-1]
    raw = (fields.get("component") or "").strip().lower()
    if raw:
        c = COMPONENTS.get(raw)
        if c is None:
            try:
                c = int(raw)
            except ValueError:
                c = -1
        if not 0 <= c < channels:
            raise InvalidRequest(
                f"component must be r, g, b or a channel number in [0, {channels - 1}] for this {what}; got "
                f"{raw[:20]!r}"
            )
        return arr[..., c]
    if channels < 3:
        return arr[..., 0]
    luma = arr[..., :3] @ LUMA  # float64
    if arr.dtype.kind in "ui":
        info = np.iinfo(arr.dtype)
        return np.clip(np.rint(luma), info.min, info.max).astype(arr.dtype)
    return luma.astype(np.float32)


def _png_is_wide_colour(data: bytes) -> bool:
    # IHDR: bit depth at byte 24, colour type at 25 (2 RGB, 4 grey+alpha, 6 RGBA)
    return data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 25 and data[24] == 16 and data[25] in (2, 4, 6)


def _open_pillow(data: bytes, name: str):
    from PIL import Image

    if _png_is_wide_colour(data):
        raise InvalidRequest(
            f"{name} is a 16-bit colour PNG, which this service's decoder would narrow to 8 bits; save the "
            f"slices as 16-bit TIFF, or as 16-bit greyscale PNG"
        )
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)  # our own limit is checked next
            return Image.open(io.BytesIO(data))
    except Image.DecompressionBombError as exc:
        raise VolumeTooLarge(f"{name}: {exc}") from None
    except Exception as exc:  # Pillow raises several types for unreadable files
        raise BadRequest(f"{name} is not a readable image: {exc}") from None


def _pillow_array(img, name: str, fields: dict[str, str]) -> np.ndarray:
    mode = img.mode
    try:
        if mode in ("1", "P", "PA", "CMYK", "YCbCr", "LAB", "HSV"):
            img = img.convert("RGBA" if "A" in mode or "transparency" in img.info else "RGB")
            if mode == "1":
                img = img.convert("L")
        arr = np.asarray(img)
    except Exception as exc:
        raise BadRequest(f"{name} could not be decoded (truncated?): {exc}") from None
    if mode == "I" and arr.size and arr.min() >= 0 and arr.max() <= 65535:
        arr = arr.astype(np.uint16)  # 16-bit PNGs open as 32-bit "I" in some Pillow versions
    if arr.ndim == 3:
        arr = pick_component(arr, fields, "image")
    return arr.astype(arr.dtype.newbyteorder("="), copy=False)


def _tiff_page(data: bytes, name: str, fields: dict[str, str]) -> np.ndarray:
    import tifffile

    try:
        with tifffile.TiffFile(io.BytesIO(data)) as tif:
            if len(tif.pages) != 1:
                raise InvalidRequest(
                    f"{name} has {len(tif.pages)} pages; a slice of a stack must be one image"
                )
            page = tif.pages[0]
            arr = page.asarray()
    except InvalidRequest:
        raise
    except Exception as exc:
        raise BadRequest(f"{name} is not a readable TIFF image (truncated?): {exc}") from None
    if arr.ndim == 3:
        arr = pick_component(arr, fields, "image")
    return arr


def _tiff_size(data: bytes, name: str) -> tuple[tuple[int, int], np.dtype]:
    import tifffile

    try:
        with tifffile.TiffFile(io.BytesIO(data)) as tif:
            page = tif.pages[0]
            return (int(page.imagewidth), int(page.imagelength)), np.dtype(page.dtype)
    except Exception as exc:
        raise BadRequest(f"{name} is not a readable TIFF image: {exc}") from None


def image_names(names: list[str]) -> list[str]:
    return sorted((n for n in names if n.lower().endswith(IMAGE_SUFFIXES)), key=natural_key)


def read_image_stack(members, names: list[str], fields: dict[str, str], max_bytes: int | None) -> Loaded:
    """Stack the images `names` (already in slice order) of a ZipMembers into one volume."""
    first = members.read(names[0])
    if names[0].lower().endswith((".tif", ".tiff")):
        (w, h), dtype = _tiff_size(first, names[0])
    else:
        img = _open_pillow(first, names[0])
        (w, h), dtype = (
            img.size,
            np.dtype(np.uint16 if img.mode.startswith("I;16") or img.mode == "I" else np.uint8),
        )
    check_claim(
        w * h * len(names), stored_itemsize(dtype), max_bytes, f"image stack ({len(names)} slices of {w}x{h})"
    )

    out = None
    for k, name in enumerate(names):
        data = first if k == 0 else members.read(name)
        if name.lower().endswith((".tif", ".tiff")):
            arr = _tiff_page(data, posixpath.basename(name), fields)
        else:
            img = _open_pillow(data, posixpath.basename(name))
            if img.size != (w, h):
                raise InvalidRequest(
                    f"slices differ in size: {name} is {img.size[0]}x{img.size[1]}, {names[0]} is {w}x{h}"
                )
            arr = _pillow_array(img, posixpath.basename(name), fields)
        if arr.shape != (h, w):
            raise InvalidRequest(
                f"slices differ in size: {name} is {arr.shape[1]}x{arr.shape[0]}, {names[0]} is {w}x{h}"
            )
        if out is None:
            out = np.empty((len(names), h, w), dtype=arr.dtype)
        elif np.result_type(out.dtype, arr.dtype) != out.dtype:
            out = out.astype(np.result_type(out.dtype, arr.dtype))
        out[k] = arr
    spacing, origin, direction = geometry_fields(fields)
    return Loaded(out, planar_spacing(fields, spacing), origin, direction)


@register(".tif", ".tiff")
def read_tiff(path: Path, fields: dict[str, str], max_bytes: int | None) -> Loaded:
    """A multi-page TIFF: pages along k; a 4-D stack (ImageJ T or several page axes) keeps the volume
    `index` names, or every frame without it."""
    import tifffile

    try:
        tif = tifffile.TiffFile(path)
    except Exception as exc:
        raise BadRequest(f"not a readable TIFF file: {exc}") from None
    with tif:
        if len(tif.series) == 1:
            series = tif.series[0]
            axes, shape, dtype, load = series.axes, list(series.shape), series.dtype, series.asarray
        else:
            # pages appended one by one form one series each: a stack when they all agree
            first = tif.series[0]
            same = all(s.shape == first.shape and s.dtype == first.dtype for s in tif.series)
            if not same or any(a not in "YXS" for a in first.axes):
                shapes = ", ".join(f"{list(s.shape)} {s.dtype}" for s in tif.series[:6])
                raise InvalidRequest(
                    f"the TIFF holds {len(tif.series)} images of differing shapes ({shapes}); the pages of a "
                    f"stack must all be the same size and type"
                )
            axes, shape, dtype = "Q" + first.axes, [len(tif.series), *first.shape], first.dtype

            def load():
                return np.stack([s.asarray() for s in tif.series])

        comp = next((a for a in "SC" if a in axes), None)
        page_axes = [a for a in axes if a not in "YX" and a != comp]
        if len(page_axes) == 0:
            raise InvalidRequest(
                "the TIFF holds a single image; a volume needs several pages (or upload a .zip of slices)"
            )
        if len(page_axes) > 2:
            raise InvalidRequest(
                f"the TIFF's axes are {axes} {shape}; voxcast reads a 3-D stack, or 4-D with index"
            )
        nz = shape[axes.index(page_axes[-1])]
        volumes = shape[axes.index(page_axes[0])] if len(page_axes) == 2 else 1
        index = pick_index(fields, volumes, "TIFF stack")
        ny, nx = shape[axes.index("Y")], shape[axes.index("X")]
        kept = volumes if index is None else 1
        check_claim(nx * ny * nz * kept, stored_itemsize(dtype), max_bytes, f"TIFF stack ({axes} {shape})")
        if max_bytes is not None:  # a 4-D file is decoded whole: bound that too
            check_claim(
                int(np.prod(shape)), np.dtype(dtype).itemsize, 4 * max_bytes, f"TIFF file ({axes} {shape})"
            )
        try:
            arr = load()
        except Exception as exc:
            raise BadRequest(f"the TIFF data could not be read (truncated?): {exc}") from None
    order = [axes.index(a) for a in page_axes] + [axes.index("Y"), axes.index("X")]
    if comp:
        order.append(axes.index(comp))
    arr = np.transpose(arr, order)
    if (volumes > 1 or len(page_axes) == 2) and index is not None:
        arr = arr[index]
    if comp:
        arr = pick_component(arr, fields, "TIFF")
    spacing, origin, direction = geometry_fields(fields)
    return Loaded(arr, planar_spacing(fields, spacing), origin, direction)
