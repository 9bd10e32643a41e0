"""`Client` and `AsyncClient`: the voxcast HTTP API as Python methods.

Both send the requests that `_calls` builds. A 503 (the render queue is full, or the renderer is being
rebuilt) is retried after the service's Retry-After, up to `retries` times; every other error answer
raises the matching `VoxcastError` subclass with the service's `detail`. `turntable` renders a turn of
frames concurrently, as many at once as the service's render queue holds (its `/healthz` says how many).
"""

from __future__ import annotations

import asyncio
import concurrent.futures as cf
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from voxcast.client import _calls as calls
from voxcast.client import movie
from voxcast.client._calls import Call, Histogram, Pick, VolumeRef
from voxcast.client.errors import raise_for, retry_after_s
from voxcast.client.presets import Preset, find
from voxcast.client.scene import Scene, TransferFunction
from voxcast.client.volume import Volume, orbit_camera

DEFAULT_TIMEOUT = httpx.Timeout(300.0, connect=10.0)  # a large still on a CPU host takes a while
DEFAULT_CONCURRENCY = 4  # when the service does not say its queue size


class _Base:
    def __init__(self, url: str, token: str | None, retries: int, max_retry_wait: float):
        self.url = url.rstrip("/")
        self.token = token
        self.retries = retries
        self.max_retry_wait = max_retry_wait
        self._presets: list[Preset] | None = None

    def _headers(self) -> dict[str, str]:
        return {"Authorization": f"Bearer {self.token}"} if self.token else {}

    def _retry_wait(self, r: httpx.Response, attempt: int) -> float | None:
        """Seconds to wait before retrying `r`, or None to give up."""
        if r.status_code != 503 or attempt >= self.retries:
            return None
        return min(retry_after_s(r) or 1.0, self.max_retry_wait)

    def _scene(
        self,
        volume: Volume,
        preset: Preset | None,
        azimuth: float,
        elevation: float,
        zoom: float,
        fields: dict[str, Any],
    ) -> Scene:
        camera = orbit_camera(volume, azimuth, elevation, zoom)
        base: dict[str, Any] = {"camera": camera}
        if preset is not None:
            tf, mode, shading = preset.build(volume)
            base |= {"transfer_function": tf, "shading": shading} | ({"mode": mode} if mode else {})
        else:
            lo, hi = volume.range
            base["transfer_function"] = TransferFunction(
                color=[(lo, 0, 0, 0), (hi, 1, 1, 1)],
                opacity=[(lo, 0), (hi, 0.5)],
                unit_distance=min(volume.spacing),
            )
        return Scene.model_validate(base | fields)

    @staticmethod
    def _concurrency(health: dict, asked: int | None) -> int:
        if asked is not None:
            if asked < 1:
                raise ValueError(f"concurrency must be >= 1, got {asked}")
            return asked
        return max(1, int(health.get("render_queue_size") or DEFAULT_CONCURRENCY))


class Client(_Base):
    """A blocking client. `Client(url, token=None)`; use it as a context manager or call `close()`.

    Thread-safe: one client can serve several threads (turntable does so).
    """

    def __init__(
        self,
        url: str = "http://127.0.0.1:8000",
        token: str | None = None,
        *,
        retries: int = 10,
        max_retry_wait: float = 30.0,
        timeout: httpx.Timeout | float = DEFAULT_TIMEOUT,
    ):
        super().__init__(url, token, retries, max_retry_wait)
        self._http = httpx.Client(base_url=self.url, headers=self._headers(), timeout=timeout)

    def close(self) -> None:
        self._http.close()

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _send(self, call: Call):
        attempt = 0
        while True:
            with call.open_files() as files:
                r = self._http.request(call.method, call.path, **call.kwargs(files))
            wait = self._retry_wait(r, attempt)
            if wait is None:
                raise_for(r)
                return call.parse(r)
            attempt += 1
            time.sleep(wait)

    def health(self) -> dict:
        """`/healthz`: status, the GL renderer, and the service's limits it reports."""
        return self._send(calls.health())

    def upload(
        self,
        data,
        *,
        name: str | None = None,
        spacing: Sequence[float] | None = None,
        origin: Sequence[float] | None = None,
        direction: Sequence[Sequence[float]] | None = None,
        **fields,
    ) -> Volume:
        """Upload a NumPy array (shape (nz, ny, nx), i fastest), a nibabel image or a file path.

        Geometry (arrays and other formats without it): `spacing` [dx, dy, dz], `origin` [x, y, z],
        `direction` 3x3 rows whose columns are the i, j, k axes. Other form fields of the service
        (`index`, `pixel_spacing`, `dims`, `dtype`, `byte_order`, ...) pass through `fields`.
        """
        return self._send(calls.upload(data, name, spacing, origin, direction, fields))

    def volumes(self) -> list[Volume]:
        return self._send(calls.volumes())

    def get(self, volume: VolumeRef) -> Volume:
        return self._send(calls.get(volume))

    def delete(self, volume: VolumeRef) -> None:
        self._send(calls.delete(volume))

    def histogram(self, volume: VolumeRef, bins: int = 256, *, frame: int | None = None) -> Histogram:
        return self._send(calls.histogram(volume, bins, frame))

    def probe(
        self, volume: VolumeRef, points, interpolation: str = "linear", *, frame: int | None = None
    ) -> np.ndarray:
        """Reconstructed values at world points (N, 3); NaN where a point is outside the volume."""
        return self._send(calls.probe(volume, points, interpolation, frame))

    def slice(
        self,
        volume: VolumeRef,
        axis: str = "k",
        index: int | None = None,
        *,
        window: float | None = None,
        level: float | None = None,
        threshold: float | None = None,
        frame: int | None = None,
        raw: bool = False,
    ):
        """One index-aligned slice as a PIL image (`raw=True`: the PNG bytes)."""
        return self._send(calls.slice_(volume, axis, index, window, level, threshold, frame, raw))

    def render(self, volume: VolumeRef, scene: Scene | dict, *, raw: bool = False):
        """The frame: a float32 (height, width, 4) array for `format="npy"`, else a PIL image
        (`raw=True`: the encoded bytes)."""
        return self._send(calls.render(volume, scene, raw))

    def pick(self, volume: VolumeRef, scene: Scene | dict, pixels) -> list[Pick]:
        """What lies under image points `[[col, row], ...]` (pixel units, [0.5, 0.5] = the top-left
        pixel's centre): one `Pick` per point."""
        return self._send(calls.pick(volume, scene, pixels))

    def presets(self) -> list[Preset]:
        """The transfer-function presets the service's web page offers (read once, then cached)."""
        if self._presets is None:
            self._presets = [self._send(calls.preset_file(n)) for n in self._send(calls.presets())]
        return self._presets

    def preset(self, name: str) -> Preset:
        """A preset by its file name (`"ct-bone"`) or display name (`"CT bone"`)."""
        return find(self.presets(), name)

    def scene(
        self,
        volume: Volume,
        preset: str | None = None,
        *,
        azimuth: float = 90.0,
        elevation: float = 0.0,
        zoom: float = 1.0,
        **fields,
    ) -> Scene:
        """A ready scene for `volume`: an orbit camera framing it, the named preset's transfer function,
        mode and shading (or a grey ramp over the value range), and any other Scene fields given."""
        return self._scene(volume, self.preset(preset) if preset else None, azimuth, elevation, zoom, fields)

    def turntable(
        self,
        volume: VolumeRef,
        scene: Scene | dict,
        frames: int = 36,
        path: str | Path = "spin.mp4",
        *,
        fps: float = 12.0,
        degrees: float = 360.0,
        concurrency: int | None = None,
        progress: bool = True,
    ) -> Path:
        """Render `frames` PNG frames turning the camera about its target around its up axis and write
        them to `path` (.mp4 or .gif). At most `concurrency` renders are in flight (default: the
        service's render-queue size); 503s are retried after Retry-After. Returns the path."""
        path = movie.check_path(path)
        scenes = movie.turntable_scenes(calls.as_scene(scene), frames, degrees)
        workers = self._concurrency(self.health(), concurrency)
        writer = movie.MovieWriter(path, fps)
        bar = movie.progress(frames, progress, path.name)
        try:
            with cf.ThreadPoolExecutor(workers) as pool:
                futures = [pool.submit(self.render, volume, s) for s in scenes]
                try:
                    for f in futures:  # written in turn order as each one is ready
                        writer.append(np.asarray(f.result().convert("RGB")))
                        bar.update(1)
                except BaseException:
                    for f in futures:
                        f.cancel()
                    raise
        finally:
            bar.close()
            writer.close()
        return path


class AsyncClient(_Base):
    """The same API, awaited: `async with AsyncClient(url) as c: v = await c.upload(arr)`."""

    def __init__(
        self,
        url: str = "http://127.0.0.1:8000",
        token: str | None = None,
        *,
        retries: int = 10,
        max_retry_wait: float = 30.0,
        timeout: httpx.Timeout | float = DEFAULT_TIMEOUT,
    ):
        super().__init__(url, token, retries, max_retry_wait)
        self._http = httpx.AsyncClient(base_url=self.url, headers=self._headers(), timeout=timeout)

    async def aclose(self) -> None:
        await self._http.aclose()

    async def __aenter__(self) -> AsyncClient:
        return self

    async def __aexit__(self, *exc) -> None:
        await self.aclose()

    async def _send(self, call: Call):
        attempt = 0
        while True:
            with call.open_files() as files:
                r = await self._http.request(call.method, call.path, **call.kwargs(files))
            wait = self._retry_wait(r, attempt)
            if wait is None:
                raise_for(r)
                return call.parse(r)
            attempt += 1
            await asyncio.sleep(wait)

    async def health(self) -> dict:
        return await self._send(calls.health())

    async def upload(
        self,
        data,
        *,
        name: str | None = None,
        spacing: Sequence[float] | None = None,
        origin: Sequence[float] | None = None,
        direction: Sequence[Sequence[float]] | None = None,
        **fields,
    ) -> Volume:
        return await self._send(calls.upload(data, name, spacing, origin, direction, fields))

    async def volumes(self) -> list[Volume]:
        return await self._send(calls.volumes())

    async def get(self, volume: VolumeRef) -> Volume:
        return await self._send(calls.get(volume))

    async def delete(self, volume: VolumeRef) -> None:
        await self._send(calls.delete(volume))

    async def histogram(self, volume: VolumeRef, bins: int = 256, *, frame: int | None = None) -> Histogram:
        return await self._send(calls.histogram(volume, bins, frame))

    async def probe(
        self, volume: VolumeRef, points, interpolation: str = "linear", *, frame: int | None = None
    ) -> np.ndarray:
        return await self._send(calls.probe(volume, points, interpolation, frame))

    async def slice(
        self,
        volume: VolumeRef,
        axis: str = "k",
        index: int | None = None,
        *,
        window: float | None = None,
        level: float | None = None,
        threshold: float | None = None,
        frame: int | None = None,
        raw: bool = False,
    ):
        return await self._send(calls.slice_(volume, axis, index, window, level, threshold, frame, raw))

    async def render(self, volume: VolumeRef, scene: Scene | dict, *, raw: bool = False):
        return await self._send(calls.render(volume, scene, raw))

    async def pick(self, volume: VolumeRef, scene: Scene | dict, pixels) -> list[Pick]:
        return await self._send(calls.pick(volume, scene, pixels))

    async def presets(self) -> list[Preset]:
        if self._presets is None:
            names = await self._send(calls.presets())
            self._presets = list(await asyncio.gather(*(self._send(calls.preset_file(n)) for n in names)))
        return self._presets

    async def preset(self, name: str) -> Preset:
        return find(await self.presets(), name)

    async def scene(
        self,
        volume: Volume,
        preset: str | None = None,
        *,
        azimuth: float = 90.0,
        elevation: float = 0.0,
        zoom: float = 1.0,
        **fields,
    ) -> Scene:
        p = await self.preset(preset) if preset else None
        return self._scene(volume, p, azimuth, elevation, zoom, fields)

    async def turntable(
        self,
        volume: VolumeRef,
        scene: Scene | dict,
        frames: int = 36,
        path: str | Path = "spin.mp4",
        *,
        fps: float = 12.0,
        degrees: float = 360.0,
        concurrency: int | None = None,
        progress: bool = True,
    ) -> Path:
        path = movie.check_path(path)
        scenes = movie.turntable_scenes(calls.as_scene(scene), frames, degrees)
        gate = asyncio.Semaphore(self._concurrency(await self.health(), concurrency))

        async def one(s: Scene):
            async with gate:
                return await self.render(volume, s)

        tasks = [asyncio.ensure_future(one(s)) for s in scenes]
        writer = movie.MovieWriter(path, fps)
        bar = movie.progress(frames, progress, path.name)
        try:
            for t in tasks:
                writer.append(np.asarray((await t).convert("RGB")))
                bar.update(1)
        finally:
            for t in tasks:
                t.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
            bar.close()
            writer.close()
        return path
