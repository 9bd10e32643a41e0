"""One thread owns the GL context and runs every GL call; async handlers await its results.

A GL context belongs to the thread that made it current, so the context is created on this thread and
never leaves it. Work arrives through a bounded queue: when it is full, `submit` raises RendererBusy (503
with Retry-After) instead of building an unbounded backlog.
"""

from __future__ import annotations

import asyncio
import logging
import os
import queue
import threading
from concurrent.futures import Future
from typing import Any, Callable

from server.errors import RendererBusy, RendererUnavailable

log = logging.getLogger("voxcast.gl")


def create_context(device_index: str | None = None):
    """A headless EGL context (GL 3.3 core at least): NVIDIA's EGL on GPU hosts, Mesa llvmpipe elsewhere."""
    import moderngl

    kwargs: dict[str, Any] = {"standalone": True, "backend": "egl", "require": 330}
    if device_index is not None:
        kwargs["device_index"] = int(device_index)
    return moderngl.create_context(**kwargs)


class GLThread:
    """Runs callables `fn(ctx)` on the thread that owns the GL context, one at a time, in order."""

    def __init__(self, queue_size: int = 8, device_index: str | None = None):
        self._queue: queue.Queue = queue.Queue(maxsize=queue_size)
        self._device_index = device_index
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._run, name="voxcast-gl", daemon=True)
        self.ctx = None
        self.info: dict[str, str] = {}
        self.error: str | None = None

    def start(self, timeout: float = 60.0) -> None:
        self._thread.start()
        self._ready.wait(timeout)
        if self.error:
            raise RendererUnavailable(f"the GL context could not be created: {self.error}")

    def _run(self) -> None:
        try:
            self.ctx = create_context(self._device_index or os.environ.get("VOXCAST_GL_DEVICE"))
            self.info = {
                "gl_renderer": self.ctx.info["GL_RENDERER"],
                "gl_version": self.ctx.info["GL_VERSION"],
                "gl_vendor": self.ctx.info["GL_VENDOR"],
            }
            log.info("GL context: %s | %s", self.info["gl_renderer"], self.info["gl_version"])
        except Exception as exc:  # reported by start() and /healthz
            self.error = f"{type(exc).__name__}: {exc}"
            self._ready.set()
            return
        self._ready.set()
        while True:
            item = self._queue.get()
            if item is None:
                break
            fn, fut = item
            if not fut.set_running_or_notify_cancel():
                continue  # the client went away while it waited: no work for nobody
            try:
                fut.set_result(fn(self.ctx))
            except BaseException as exc:
                fut.set_exception(exc)
        self.ctx.release()

    @property
    def queue_depth(self) -> int:
        return self._queue.qsize()

    def submit(self, fn: Callable[[Any], Any]) -> Future:
        if self.ctx is None:
            raise RendererUnavailable(f"the GL context is not available: {self.error or 'not started'}")
        fut: Future = Future()
        try:
            self._queue.put_nowait((fn, fut))
        except queue.Full:
            raise RendererBusy(
                f"the renderer is busy ({self._queue.maxsize} renders waiting); retry shortly", retry_after_s=1
            ) from None
        return fut

    async def run(self, fn: Callable[[Any], Any]) -> Any:
        """Submit and await; if the awaiting request is cancelled, the queued work is cancelled too."""
        fut = self.submit(fn)
        try:
            return await asyncio.wrap_future(fut)
        except asyncio.CancelledError:
            fut.cancel()
            raise

    def call(self, fn: Callable[[Any], Any], timeout: float | None = None) -> Any:
        """Blocking variant for non-async callers (tests, benchmarks)."""
        return self.submit(fn).result(timeout)

    def stop(self) -> None:
        if self._thread.is_alive():
            self._queue.put(None)
            self._thread.join(timeout=10)
