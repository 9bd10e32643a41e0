"""One thread owns the GL context and runs every GL call; async handlers await its results.

A GL context belongs to the thread that made it current, so the context is created on this thread and
never leaves it. Work arrives through a bounded queue: when it is full, `submit` raises RendererBusy (503
with Retry-After) instead of building an unbounded backlog. Work whose caller went away before it started
is dropped (its future is cancelled), so nobody's render is drawn for nobody.

Recovery: a job that fails with a GL fault (a moderngl error, or a GL error flag such as
GL_OUT_OF_MEMORY / GL_CONTEXT_LOST left after it) makes the thread throw the context away and build a
new one, with the per-context state (`setup(ctx)`, e.g. the renderer with its compiled programs; volume
textures are re-uploaded lazily). Meanwhile `status` is "degraded" with the reason, and queued jobs wait
for the new context. The failed job itself gets RendererUnavailable (503), which a client may retry.
"""

from __future__ import annotations

import asyncio
import logging
import os
import queue
import threading
from collections.abc import Callable
from concurrent.futures import Future
from typing import Any

import moderngl

from server.errors import RendererBusy, RendererUnavailable

log = logging.getLogger("voxcast.gl")

IDLE_PAUSE_S = 0.02  # seconds without a job before a piece of idle work (GLThread.idle)


def create_context(device_index: str | None = None, require: int = 330):
    """A headless EGL context (GL 3.3 core at least; 4.3 for the compute march): NVIDIA's EGL on GPU hosts,
    Mesa llvmpipe elsewhere."""
    kwargs: dict[str, Any] = {"standalone": True, "backend": "egl", "require": require}
    if device_index is not None:
        kwargs["device_index"] = int(device_index)
    return moderngl.create_context(**kwargs)


class GLFault(Exception):
    """A failure of the GL context itself (raise it, or any moderngl.Error, to make the thread recover)."""


class GLThread:
    """Runs callables `fn(ctx)` on the thread that owns the GL context, one at a time, in order."""

    def __init__(self, queue_size: int = 8, device_index: str | None = None,
                 setup: Callable[[Any], Any] | None = None, teardown: Callable[[Any], None] | None = None,
                 require: int = 330):
        self._queue: queue.Queue = queue.Queue(maxsize=queue_size)
        self._device_index = device_index
        self._require = require  # the GL version asked of EGL (430 for VOXCAST_MARCH=compute)
        self._setup, self._teardown = setup, teardown
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._run, name="voxcast-gl", daemon=True)
        self.ctx = None
        self.state: Any = None  # what setup(ctx) made, e.g. the renderer
        self.info: dict[str, str] = {}
        self.error: str | None = None  # why there is no context (start failed for good)
        self.degraded: str | None = None  # why the context is being rebuilt right now
        self.restarts = 0
        self.drawing = False  # a job (a render, an upload) is running on the thread now; never idle work
        # work for when no job waits, `idle(ctx) -> bool` (whether there is more), e.g. building the shader
        # variants the boot left (Renderer.compile_next); set by setup, dropped when it says it is done
        self.idle: Callable[[Any], bool] | None = None

    # -- life ---------------------------------------------------------------------------------------
    def start(self, timeout: float = 600.0) -> None:
        self._thread.start()
        self._ready.wait(timeout)
        if self.error:
            raise RendererUnavailable(f"the GL context could not be created: {self.error}")

    def _open(self) -> None:
        self.ctx = create_context(self._device_index or os.environ.get("VOXCAST_GL_DEVICE"), self._require)
        self.info = {
            "gl_renderer": self.ctx.info["GL_RENDERER"],
            "gl_version": self.ctx.info["GL_VERSION"],
            "gl_vendor": self.ctx.info["GL_VENDOR"],
        }
        log.info("GL context: %s | %s", self.info["gl_renderer"], self.info["gl_version"])
        self.state = self._setup(self.ctx) if self._setup else None

    def _close(self) -> None:
        try:
            if self.state is not None and self._teardown:
                self._teardown(self.state)
        except Exception as exc:  # a broken context may fail to release; it is dropped anyway
            log.warning("GL teardown failed: %s", exc)
        self.state = None
        if self.ctx is not None:
            try:
                self.ctx.release()
            except Exception as exc:
                log.warning("GL context release failed: %s", exc)
        self.ctx = None

    def _recover(self, reason: str) -> None:
        self.degraded = reason
        log.error("GL fault (%s): rebuilding the context", reason)
        self._close()
        try:
            self._open()
        except Exception as exc:
            self.error = f"{type(exc).__name__}: {exc}"
            log.error("GL context could not be rebuilt: %s", self.error)
            return
        self.restarts += 1
        self.degraded = None
        log.info("GL context rebuilt (restart %d)", self.restarts)

    def _run(self) -> None:
        try:
            self._open()
        except Exception as exc:  # reported by start() and /healthz
            self.error = f"{type(exc).__name__}: {exc}"
            self._ready.set()
            return
        self._ready.set()
        while True:
            if self.idle is not None and self.ctx is not None:
                # idle work only after IDLE_PAUSE_S without a job: the wait releases the GIL, which a piece
                # of idle work (a shader build in the driver) holds, so the event loop runs between pieces;
                # a job that arrives during a piece waits for that piece alone
                try:
                    item = self._queue.get(timeout=IDLE_PAUSE_S)
                except queue.Empty:
                    self._run_idle()
                    continue
            else:
                item = self._queue.get()
            if item is None:
                break
            fn, fut = item
            if not fut.set_running_or_notify_cancel():
                continue  # the client went away while it waited: no work for nobody
            if self.ctx is None:
                fut.set_exception(RendererUnavailable(f"the GL context is not available: {self.error}"))
                continue
            self.drawing = True
            try:
                result = fn(self.ctx)
                flag = self.ctx.error
                if flag in ("GL_OUT_OF_MEMORY", "GL_CONTEXT_LOST"):
                    raise GLFault(flag)
                fut.set_result(result)
            except BaseException as exc:
                if isinstance(exc, (GLFault, moderngl.Error)):
                    self._recover(f"{type(exc).__name__}: {exc}")
                    fut.set_exception(RendererUnavailable(
                        "the GL renderer failed and was restarted; retry the request"))
                else:
                    fut.set_exception(exc)
            finally:
                self.drawing = False
        self._close()

    def _run_idle(self) -> None:
        idle = self.idle
        try:
            more = idle(self.ctx)
        except RendererUnavailable as exc:  # no renderer (being rebuilt): its setup sets new idle work
            log.warning("GL idle work dropped: %s", exc)
            more = False
        except Exception as exc:  # a shader bug in a variant built after boot: logged, the rest goes on
            log.error("GL idle work failed: %s", exc)
            more = True
        if not more and self.idle is idle:
            self.idle = None

    def stop(self) -> None:
        if self._thread.is_alive():
            self._queue.put(None)
            self._thread.join(timeout=30)

    # -- status -------------------------------------------------------------------------------------
    @property
    def status(self) -> str:
        if self.ctx is None or self.error:
            return "unavailable"
        return "degraded" if self.degraded else "ok"

    @property
    def queue_depth(self) -> int:
        return self._queue.qsize()

    # -- work ---------------------------------------------------------------------------------------
    def submit(self, fn: Callable[[Any], Any]) -> Future:
        if self.error:
            raise RendererUnavailable(f"the GL context is not available: {self.error}")
        if not self._ready.is_set():
            raise RendererUnavailable("the GL context is not started")
        fut: Future = Future()
        try:
            self._queue.put_nowait((fn, fut))
        except queue.Full:
            raise RendererBusy(
                f"the renderer is busy ({self._queue.maxsize} renders waiting); retry shortly",
                retry_after_s=1
            ) from None
        return fut

    async def run(self, fn: Callable[[Any], Any], gone: Callable[[], Any] | None = None,
                  poll_s: float = 0.1) -> Any:
        """Submit and await. If the awaiting task is cancelled, or the coroutine `gone()` says the client
        disconnected while the job still waits in the queue, the job is cancelled (never drawn)."""
        fut = self.submit(fn)
        waiter = asyncio.wrap_future(fut)
        try:
            if gone is None:
                return await waiter
            while True:
                done, _ = await asyncio.wait({waiter}, timeout=poll_s)
                if done:
                    return waiter.result()
                if await gone():
                    fut.cancel()
                    raise asyncio.CancelledError("client disconnected")
        except asyncio.CancelledError:
            fut.cancel()
            raise

    def call(self, fn: Callable[[Any], Any], timeout: float | None = None) -> Any:
        """Blocking variant for non-async callers (start-up, tests, benchmarks)."""
        return self.submit(fn).result(timeout)
