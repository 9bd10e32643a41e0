"""The npy body sent as its parts (server/api/encode.py): byte for byte what np.save writes, for any frame."""

from __future__ import annotations

import io

import numpy as np
import pytest

from server.api.encode import encode, encode_parts, npy_parts


def np_save(frame: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(frame, dtype=np.float32), allow_pickle=False)
    return buf.getvalue()


@pytest.mark.parametrize("shape", [(1, 1, 4), (8, 8, 4), (3, 77, 4), (192, 192, 4), (1000, 10, 4),
                                   (2048, 2048, 4)])
def test_npy_parts_are_np_save_bytes(shape):
    frame = np.random.default_rng(len(shape) + shape[0]).random(shape, dtype=np.float32)
    header, payload = npy_parts(frame)
    assert header + payload == np_save(frame)
    assert encode(frame, "npy")[0] == np_save(frame)
    assert payload.obj is frame  # the frame's own memory: no copy of the payload


def test_npy_parts_of_a_flipped_or_float64_frame_are_np_save_bytes():
    rng = np.random.default_rng(3)
    flipped = rng.random((16, 9, 4), dtype=np.float32)[::-1]  # not C-contiguous: copied once
    assert b"".join(npy_parts(flipped)) == np_save(flipped)
    wide = rng.random((5, 6, 4))  # float64: stored as float32, as before
    assert b"".join(npy_parts(wide)) == np_save(wide)
    assert np.load(io.BytesIO(b"".join(npy_parts(wide)))).dtype == np.float32


@pytest.mark.parametrize("fmt", ["png", "jpeg", "webp"])
def test_eight_bit_formats_are_one_part(fmt):
    frame = np.random.default_rng(0).random((12, 10, 4), dtype=np.float32)
    parts, media_type = encode_parts(frame, fmt)
    assert len(parts) == 1 and media_type == f"image/{fmt}"
    assert parts[0] == encode(frame, fmt)[0]
