"""`/metrics` in the Prometheus text format (prometheus_client), with one registry per app."""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import Response
from prometheus_client import (
    CONTENT_TYPE_LATEST,
    CollectorRegistry,
    Counter,
    Gauge,
    Histogram,
    ProcessCollector,
    generate_latest,
)

from server.api.schemas import error_responses

router = APIRouter(tags=["metrics"])


class Metrics:
    def __init__(self):
        self.registry = CollectorRegistry()
        ProcessCollector(registry=self.registry)  # process_resident_memory_bytes, cpu seconds, open fds
        self.requests = Counter("voxcast_http_requests_total", "HTTP requests", ["method", "route", "status"],
                                registry=self.registry)
        self.latency = Histogram("voxcast_http_request_seconds", "HTTP request latency", ["route"],
                                 buckets=(0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10, 30),
                                 registry=self.registry)
        self.renders = Counter("voxcast_renders_total", "renders finished", ["mode", "format"],
                               registry=self.registry)
        self.render_seconds = Histogram("voxcast_render_seconds", "GL time per render", ["mode"],
                                        buckets=(0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10),
                                        registry=self.registry)
        self.queue_depth = Gauge("voxcast_render_queue_depth", "renders waiting for the GL thread",
                                 registry=self.registry)
        self.drawing = Gauge("voxcast_render_drawing",
                             "1 while the GL thread runs a job (a render, an upload)",
                             registry=self.registry)
        self.gpu_bytes = Gauge("voxcast_gpu_texture_bytes", "GPU memory held by volume textures",
                               registry=self.registry)
        self.gpu_volumes = Gauge("voxcast_gpu_volumes_resident", "volumes with textures on the GPU",
                                 registry=self.registry)
        self.volumes = Gauge("voxcast_volumes_stored", "volumes in the store", registry=self.registry)
        self.volume_bytes = Gauge("voxcast_volume_bytes_stored", "bytes of stored volume data",
                                  registry=self.registry)

    def observe_request(self, method: str, route: str, status: int, seconds: float) -> None:
        if route == "/metrics":
            return
        self.requests.labels(method, route, str(status)).inc()
        self.latency.labels(route).observe(seconds)


@router.get("/metrics", summary="Prometheus metrics", response_class=Response,
            responses={200: {"content": {"text/plain": {}}, "description": "Prometheus text format"},
                       **error_responses(401)})
async def metrics(request: Request):
    m: Metrics = request.app.state.metrics
    state = request.app.state
    infos = state.store.infos(fresh=False)  # what is known now: /metrics never waits on a remote store
    m.volumes.set(len(infos))
    m.volume_bytes.set(sum(i["bytes"] for i in infos))
    stats = await state.render.stats()  # a snapshot the GL thread made: never its live dictionaries
    m.queue_depth.set(stats.queue_depth)
    m.drawing.set(int(stats.drawing))
    m.gpu_bytes.set(stats.renderer.gpu_bytes)
    m.gpu_volumes.set(len(stats.renderer.resident_volumes))
    return Response(generate_latest(m.registry), media_type=CONTENT_TYPE_LATEST)
