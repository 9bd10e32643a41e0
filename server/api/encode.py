"""Image encoding of a rendered frame (float32 (H, W, 4), linear RGB + alpha, row 0 at the top).

Runs off the GL thread (the router calls it through asyncio.to_thread). 8-bit formats store
round(255 clamp(value, 0, 1)) per RGB channel with no transfer curve; `npy` is the float32 frame itself.
Every encoder is deterministic (same frame -> same bytes), which is what makes the ETag meaningful.

`encode_parts` gives the body as the buffers it is made of, so that the router hashes and sends them without
joining: an npy body is its 128-byte header and then the frame's own memory (a view, no copy) instead of
np.save's copy of the payload into a BytesIO (1.0 ms a 512x512 frame, 4 MB, on this machine).

Settings, from measurement (a 512x512 render of the demo head, Pillow 13, this 2-core machine under load;
`python /tmp/bench.py`-style loop, medians of 5): PNG compress_level 1: 41 ms, 247 kB; level 3: 79 ms;
level 6: 109 ms, 228 kB -- level 1 is 2.6x faster for 8 % more bytes, so 1. WebP quality 90: method 0
15 ms / 29 kB, method 2 18 ms / 23.5 kB, method 4 (Pillow's default) 40 ms / 23.1 kB, method 6 102 ms
-- method 2 keeps the size of 4 at less than half the time. JPEG quality 90: 7 ms. npy: 1 ms.
"""

from __future__ import annotations

import io

import numpy as np
from numpy.lib import format as npy_format
from PIL import Image

PNG_COMPRESS_LEVEL = 1
WEBP_METHOD = 2

Parts = tuple[bytes | memoryview, ...]  # a body as the buffers it is made of, in order

MEDIA_TYPES = {"png": "image/png", "jpeg": "image/jpeg", "webp": "image/webp", "npy": "application/x-npy"}


def quantise(frame: np.ndarray) -> np.ndarray:
    """RGB as uint8 (H, W, 3): round(255 clamp(v, 0, 1))."""
    rgb = np.clip(frame[..., :3], 0.0, 1.0) * 255.0
    return np.floor(rgb + 0.5).astype(np.uint8)  # round half up, not numpy's half-to-even


def npy_parts(frame: np.ndarray) -> tuple[bytes, memoryview]:
    """The bytes np.save writes for the float32 frame, as (header, payload): the payload is the frame's
    memory as bytes (copied only if the frame is not C-contiguous float32). The header is the .npy 1.0
    header, which np.save also picks for any array whose header fits in 64 KiB (every frame shape)."""
    array = np.ascontiguousarray(frame, dtype=np.float32)
    header = io.BytesIO()
    npy_format.write_array_header_1_0(header, npy_format.header_data_from_array_1_0(array))
    return header.getvalue(), memoryview(array).cast("B")


def encode_parts(frame: np.ndarray, fmt: str, quality: int = 90) -> tuple[Parts, str]:
    """(the body's parts in order, media type) of the frame in the asked format: their concatenation is the
    body (one part for the 8-bit formats, two for npy: module docstring)."""
    if fmt == "npy":
        return npy_parts(frame), MEDIA_TYPES[fmt]
    buf = io.BytesIO()
    img = Image.fromarray(quantise(frame), "RGB")
    if fmt == "png":
        img.save(buf, format="PNG", compress_level=PNG_COMPRESS_LEVEL)
    elif fmt == "jpeg":
        img.save(buf, format="JPEG", quality=int(quality))
    elif fmt == "webp":
        img.save(buf, format="WEBP", quality=int(quality), method=WEBP_METHOD)
    else:
        raise ValueError(f"unknown image format {fmt!r}")
    return (buf.getvalue(),), MEDIA_TYPES[fmt]


def encode(frame: np.ndarray, fmt: str, quality: int = 90) -> tuple[bytes, str]:
    """(body, media type) of the frame in the asked format, as one bytes object."""
    parts, media_type = encode_parts(frame, fmt, quality)
    return b"".join(parts), media_type
