"""Image encoding of a rendered frame (float32 (H, W, 4), linear RGB + alpha, row 0 at the top).

Runs off the GL thread (the router calls it through asyncio.to_thread). 8-bit formats store
round(255 clamp(value, 0, 1)) per RGB channel with no transfer curve; `npy` is the float32 frame itself.
Every encoder is deterministic (same frame -> same bytes), which is what makes the ETag meaningful.

Settings, from measurement on this platform (512x512 render of the demo head, Pillow; see the report in
README / the commit): PNG compress_level 1 (level 6 costs ~4x the time for ~10-20% smaller files),
JPEG at scene.jpeg_quality with Pillow's default 4:2:0 subsampling, WebP lossy at scene.jpeg_quality
with method 2 (method 4, the default, is ~2x slower for a few percent).
"""

from __future__ import annotations

import io

import numpy as np
from PIL import Image

PNG_COMPRESS_LEVEL = 1
WEBP_METHOD = 2

MEDIA_TYPES = {"png": "image/png", "jpeg": "image/jpeg", "webp": "image/webp", "npy": "application/x-npy"}


def quantise(frame: np.ndarray) -> np.ndarray:
    """RGB as uint8 (H, W, 3): round(255 clamp(v, 0, 1))."""
    rgb = np.clip(frame[..., :3], 0.0, 1.0) * 255.0
    return np.floor(rgb + 0.5).astype(np.uint8)  # round half up, not numpy's half-to-even


def encode(frame: np.ndarray, fmt: str, quality: int = 90) -> tuple[bytes, str]:
    """(body, media type) of the frame in the asked format."""
    buf = io.BytesIO()
    if fmt == "npy":
        np.save(buf, np.ascontiguousarray(frame, dtype=np.float32), allow_pickle=False)
    else:
        img = Image.fromarray(quantise(frame), "RGB")
        if fmt == "png":
            img.save(buf, format="PNG", compress_level=PNG_COMPRESS_LEVEL)
        elif fmt == "jpeg":
            img.save(buf, format="JPEG", quality=int(quality))
        elif fmt == "webp":
            img.save(buf, format="WEBP", quality=int(quality), method=WEBP_METHOD)
        else:
            raise ValueError(f"unknown image format {fmt!r}")
    return buf.getvalue(), MEDIA_TYPES[fmt]
