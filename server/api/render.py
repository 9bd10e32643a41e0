"""POST /volumes/{id}/render: a Scene in, an image out (docs/api.md, "Render").

The flow keeps the GL thread busy only with GL and the event loop free: the request's scene becomes the
core scene here (once), the render service (server/render/service.py) makes the plan on a worker thread
and draws the frame on the GL thread, and encoding runs on a worker thread. The same request
gives the same bytes, so the body's hash is the ETag (and If-None-Match answers 304).

The body leaves as the buffers the encoder made (server/api/encode.py, encode_parts: for npy the header and
the frame's own memory), hashed and sent one after the other, never joined into one bytes object. The hash
is BLAKE3 (128 bits of it, as the sha256 prefix before): a cryptographic hash, so the ETag stays a strong
validator of the body's bytes, at 0.7 ms for a 512x512 npy body (4 MB) where sha256 took 3.6 ms here.
"""

from __future__ import annotations

import asyncio
import time

import blake3
from fastapi import APIRouter, Request, Response
from starlette.types import Receive, Scope, Send

from server.api.encode import Parts, encode_parts
from server.api.schemas import Scene, error_responses
from server.core.domain import check_domain

router = APIRouter(tags=["render"])


@router.post(
    "/volumes/{volume_id}/render",
    summary="Render a volume (ray casting) and return the image",
    response_class=Response,
    responses={
        200: {
            "content": {t: {} for t in ("image/png", "image/jpeg", "image/webp", "application/x-npy")},
            "description": "The image; headers Server-Timing (render;dur=ms), X-Sample-Distance (the "
            "smallest step used), X-Sample-Distance-Max (the largest: more than X-Sample-Distance only with "
            "error_target's per-brick steps), "
            "X-Render-Size (the ray-cast width x height), X-Render-Variant (the shader variant that ran; "
            "ending in /compute on a host with VOXCAST_MARCH=compute), "
            "ETag; X-Error-Estimate (rmse=...; max=...) when the scene asks for estimate_error",
        },
        304: {"description": "If-None-Match matched the image's ETag"},
        **error_responses(401, 404, 413, 422, 503),
    },
)
async def render_volume(volume_id: str, scene: Scene, request: Request) -> Response:
    state = request.app.state
    renderer = state.render
    # one worker-thread hop for everything before the GL thread (with the object store the volume may be
    # fetched; the first check of a float32 label volume scans it; the plan checks limits over the frame):
    # each hop costs a thread wake-up, which an 8x8 drag frame paid three times (docs/performance.md)
    volume, core_scene, label_volume, plan = await asyncio.to_thread(_prepare, state, volume_id, scene)
    # a render still waiting when its client disconnects is dropped, never drawn
    frame = await renderer.render(volume, plan, gone=request.is_disconnected)
    render_ms = frame.ms
    state.metrics.renders.labels(scene.mode, scene.format).inc()
    state.metrics.render_seconds.labels(scene.mode).observe(render_ms / 1e3)
    if not state.store.known(volume_id):  # deleted while it rendered: do not keep its texture until eviction
        renderer.release(volume_id)

    estimated, estimate_ms = None, 0.0
    if core_scene.estimate_error:  # a companion frame; this frame and its bytes stay as they are
        t = time.perf_counter()
        estimated = await renderer.error_estimate(core_scene, volume, plan, frame.image, label_volume,
                                                  gone=request.is_disconnected)
        estimate_ms = (time.perf_counter() - t) * 1e3

    parts, media_type, etag, encode_ms = await asyncio.to_thread(_encode, frame.image, scene.format,
                                                                 scene.jpeg_quality)
    headers = {
        "Server-Timing": f"render;dur={render_ms:.2f}, encode;dur={encode_ms:.2f}",
        "X-Sample-Distance": repr(float(plan.sample_distance)),  # the smallest step (v1: the one step)
        "X-Sample-Distance-Max": repr(float(plan.sample_distance_max)),  # the largest (error_target)
        # the rays cast (resolution_scale < 1: fewer; the compute path refines by casting every pixel's ray)
        "X-Render-Size": "{}x{}".format(*frame.rays),
        "X-Render-Variant": frame.variant,  # the shader variant that drew it (server/render/binding.py)
        "ETag": etag,
        "Cache-Control": "no-cache",
    }
    if estimated is not None:
        headers["X-Error-Estimate"] = estimated.header()
        headers["Server-Timing"] += f", estimate;dur={estimate_ms:.2f}"
    if etag in [t.strip() for t in request.headers.get("if-none-match", "").split(",")]:
        return Response(status_code=304, headers=headers)
    return PartsResponse(parts, media_type, headers)


class PartsResponse(Response):
    """A 200 whose body is sent as the buffers it is made of, one ASGI body message each (uvicorn writes
    each to the socket as it is): Content-Length is their sum, the bytes on the wire their concatenation."""

    def __init__(self, parts: Parts, media_type: str, headers: dict[str, str]):
        self.parts = parts
        # Content-Length given (last, where starlette would add it): the body attribute stays empty
        super().__init__(None, media_type=media_type,
                         headers={**headers, "Content-Length": str(sum(len(p) for p in parts))})

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        await send({"type": "http.response.start", "status": self.status_code, "headers": self.raw_headers})
        last = len(self.parts) - 1
        for i, part in enumerate(self.parts):
            await send({"type": "http.response.body", "body": part, "more_body": i < last})


def _prepare(state, volume_id: str, scene: Scene):
    """Worker thread: the volume (the frame the scene names), the core scene, the label volume, the checks
    that need them and the plan, in the order a client sees errors: 404, 422 on frame, 503, 422."""
    volume = state.store.get(volume_id).at_frame(scene.frame)
    state.render.check_available()  # 503 before any work when there is no GL context
    core_scene = scene.to_core()  # the one conversion to core types
    label_volume = (state.store.get(core_scene.labels.volume_id) if core_scene.labels is not None else None)
    check_domain(core_scene, volume.dims, label_volume)
    if label_volume is not None:
        label_volume = label_volume.at_frame(core_scene.labels.frame)
    return volume, core_scene, label_volume, state.render.build_plan(core_scene, volume, label_volume)


def _encode(image, fmt: str, quality: int) -> tuple[Parts, str, str, float]:
    """Worker thread: (the body's parts, media type, ETag, encode ms); the hash of a big body stays off
    the event loop."""
    t = time.perf_counter()
    parts, media_type = encode_parts(image, fmt, quality)
    encode_ms = (time.perf_counter() - t) * 1e3
    digest = blake3.blake3()
    for part in parts:  # the body's hash, part after part: the same digest as of their concatenation
        digest.update(part)
    return parts, media_type, '"' + digest.hexdigest(length=16) + '"', encode_ms
