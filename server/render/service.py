"""The render service: what the API may ask of the renderer, and nothing more.

    plan  = await service.plan(scene, volume)     # off the event loop (TF and label tables, limits)
    plan  = service.build_plan(scene, volume)     # the same, from a thread already off the event loop
    frame = await service.render(volume, plan)    # on the GL thread; Frame(image, ms, variant)
    est   = await service.error_estimate(scene, volume, plan, frame.image)  # Scene.estimate_error
    service.release(volume_id)                     # thread-safe: the volume's textures go at the next chance
    stats = await service.stats()                  # a snapshot taken ON the GL thread

The GL thread's objects (the renderer, its texture and table caches) are only ever touched on that
thread. The API used to read them from its own thread (`/metrics` summed the texture cache while the GL
thread evicted from it: "OrderedDict mutated during iteration" under load); now the GL thread publishes a
frozen snapshot after every job it runs for the service and after every context (re)build, and readers
take the latest one: never a half-mutated dictionary, and never a wait behind a queue of renders (so
/healthz answers while the renderer is busy).
"""

from __future__ import annotations

import asyncio
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from server.config import Settings
from server.core.error_estimate import ErrorEstimate, estimate
from server.core.scene import Scene
from server.errors import RendererBusy, RendererUnavailable
from server.render.estimate import companion_plan, plan_error_model
from server.render.gl_thread import GLThread
from server.render.plan import RenderPlan, build_plan
from server.render.programs import gl_version_for
from server.render.renderer import Frame, Renderer
from server.volumes.model import Volume


@dataclass(frozen=True)
class RendererSnapshot:
    """What the GL thread's renderer holds, as of its last job (made on the GL thread)."""

    gpu_bytes: int = 0  # volume textures, brick grids, corner textures, TF tables, frame buffers
    resident_volumes: tuple[str, ...] = ()  # volume ids with a texture on the GPU (some frame), sorted
    # volume id -> frames on the GPU
    resident_frames: dict[str, tuple[int, ...]] = field(default_factory=dict)
    programs: int = 0  # compiled shader variants
    march: str = "fragment"  # the ray march's stage on this host (Settings.march): fragment or compute


@dataclass(frozen=True)
class RenderStats:
    """The service's state for /healthz and /metrics."""

    status: str  # "ok", "degraded" (the GL context is being rebuilt) or "unavailable"
    detail: str | None  # why, when not "ok"
    gl: dict[str, str] = field(default_factory=dict)  # gl_renderer, gl_version, gl_vendor
    restarts: int = 0  # GL contexts rebuilt after faults
    queue_depth: int = 0  # renders waiting for the GL thread
    drawing: bool = False  # a job runs on the GL thread now
    renderer: RendererSnapshot = RendererSnapshot()


class RenderService:
    """Owns the GL thread and its renderer; created and started in the app's lifespan."""

    def __init__(self, settings: Settings):
        self.settings = settings
        self._snapshot = RendererSnapshot()
        self.gl = GLThread(settings.render_queue_size, settings.gl_device, setup=self._setup,
                           teardown=lambda renderer: renderer.release(),
                           require=gl_version_for(settings.march))  # 4.3 for the compute march

    # -- life ---------------------------------------------------------------------------------------
    def _setup(self, ctx) -> Renderer:
        """GL thread: the renderer for a new context (the boot set of shader variants compiled: a bug fails
        here; the other variants are built next, whenever no render waits)."""
        renderer = Renderer(ctx, self.settings)
        self._publish(renderer)
        self.gl.idle = self._job(renderer_compile_next)
        return renderer

    def start(self) -> None:
        """Start the GL thread; RendererUnavailable when no context can be made (error says why)."""
        self.gl.start()

    def stop(self) -> None:
        self.gl.stop()  # releases the renderer's GL objects, then the context

    @property
    def error(self) -> str | None:
        """Why the renderer could not start, for good (None while it runs)."""
        return self.gl.error

    @property
    def info(self) -> dict[str, str]:
        return dict(self.gl.info)

    # -- work ---------------------------------------------------------------------------------------
    def check_available(self) -> None:
        """RendererUnavailable (503) when there is no GL context to render with."""
        if self.gl.state is None:
            raise RendererUnavailable(f"the renderer is not available: {self.gl.error or 'no GL context'}")

    async def plan(self, scene: Scene, volume: Volume, labels: Volume | None = None) -> RenderPlan:
        """build_plan on a worker thread: the event loop keeps serving while it runs (TF tables, label
        tables, limits over the whole frame)."""
        return await asyncio.to_thread(self.build_plan, scene, volume, labels)

    def build_plan(self, scene: Scene, volume: Volume, labels: Volume | None = None) -> RenderPlan:
        """The plan, made on the calling thread: for a caller already off the event loop."""
        return build_plan(scene, volume, self.settings, labels)

    async def render(self, volume: Volume, plan: RenderPlan,
                     gone: Callable[[], Awaitable[bool]] | None = None) -> Frame:
        """Draw a frame on the GL thread. RendererBusy (queue full) or RendererUnavailable (no context)
        at once; a job still queued when `gone()` says the client left is dropped, never drawn."""
        self.check_available()
        return await self.gl.run(self._job(lambda renderer: renderer.draw(volume, plan)), gone=gone)

    async def error_estimate(self, scene: Scene, volume: Volume, plan: RenderPlan, image: np.ndarray,
                             labels: Volume | None = None,
                             gone: Callable[[], Awaitable[bool]] | None = None) -> ErrorEstimate:
        """The estimate of a drawn frame's error (`estimate_error`): its companion frame
        (server/render/estimate.py) drawn, the difference Richardson-scaled (server/core/error_estimate.py).
        The frame itself is not touched."""
        other_plan, ratio = await asyncio.to_thread(companion_plan, scene, volume, self.settings, plan,
                                                    labels)
        other = await self.render(volume, other_plan, gone=gone)
        return await asyncio.to_thread(estimate, image, other.image, ratio, plan_error_model(plan))

    def release(self, volume_id: str) -> None:
        """Drop a volume's GPU textures (thread-safe; the store's delete hook). The release is marked at
        once and done by the GL thread now, or, when its queue is full, before its next frame."""
        renderer = self.gl.state
        if renderer is None:
            return
        renderer.schedule_release(volume_id)  # thread-safe: a set under a lock
        try:
            self.gl.submit(self._job(lambda r: r.release_pending()))
        except (RendererBusy, RendererUnavailable):
            pass

    async def stats(self) -> RenderStats:
        """The latest snapshot the GL thread published, with the thread's status and queue depth."""
        gl = self.gl
        status = gl.status
        detail = None if status == "ok" else (gl.degraded if status == "degraded"
                                              else gl.error or "GL context not up")
        return RenderStats(status, detail, dict(gl.info), gl.restarts, gl.queue_depth, gl.drawing,
                           self._snapshot)

    # -- the GL thread's side -----------------------------------------------------------------------
    def _job(self, fn: Callable[[Renderer], Any]) -> Callable[[Any], Any]:
        """A GL-thread job running fn on the live renderer (the new one after a rebuild), then
        publishing the snapshot."""

        def job(_ctx) -> Any:
            renderer = self.gl.state
            if renderer is None:
                raise RendererUnavailable(
                    f"the renderer is not available: {self.gl.error or 'no GL context'}")
            try:
                return fn(renderer)
            finally:
                self._publish(renderer)

        return job

    def _publish(self, renderer: Renderer) -> None:
        """GL thread only: one reference assignment, so a reader sees the old snapshot or the new one."""
        frames: dict[str, list[int]] = {}
        for vid, frame in renderer.textures.resident:
            frames.setdefault(vid, []).append(frame)
        self._snapshot = RendererSnapshot(renderer.gpu_bytes, tuple(sorted(frames)),
                                          {vid: tuple(sorted(f)) for vid, f in frames.items()},
                                          len(renderer.programs), renderer.march)


def renderer_compile_next(renderer: Renderer) -> bool:
    """One variant the boot left (Renderer.compile_next), on the live renderer."""
    return renderer.compile_next()
