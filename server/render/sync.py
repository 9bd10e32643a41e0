"""Wait for the GPU without holding Python's GIL.

moderngl's calls keep the GIL while they run, and a read-back (`fbo.read`) is where the driver waits for
the frame to finish: on llvmpipe that is the whole render, seconds during which the event loop, probes and
uploads all stall (measured: another thread got 3 of ~10,000 ticks during an 11 s render). glFinish called
through ctypes releases the GIL while it waits, so the read-back that follows finds the frame done.
The function pointer comes from eglGetProcAddress, which EGL 1.5 (Mesa, NVIDIA) answers for core GL
functions; if it cannot be had, waiting falls back to the read-back itself (correct, only not GIL-free).
"""

from __future__ import annotations

import ctypes
import logging
from collections.abc import Callable

log = logging.getLogger("voxcast.gl")


def gil_free_finish() -> Callable[[], None]:
    """A glFinish for the context current on this thread that releases the GIL while it waits."""
    try:
        egl = ctypes.CDLL("libEGL.so.1")
        egl.eglGetProcAddress.restype = ctypes.c_void_p
        egl.eglGetProcAddress.argtypes = [ctypes.c_char_p]
        address = egl.eglGetProcAddress(b"glFinish")
    except (OSError, AttributeError) as exc:
        log.warning("glFinish through EGL unavailable (%s): renders will hold the GIL while they run", exc)
        return lambda: None
    if not address:
        log.warning("eglGetProcAddress has no glFinish: renders will hold the GIL while they run")
        return lambda: None
    return ctypes.CFUNCTYPE(None)(address)  # ctypes drops the GIL for the duration of the call
