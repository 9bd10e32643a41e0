"""Health for people and orchestrators.

/healthz: the renderer ("ok", "degraded" while the GL context is rebuilt, or "unavailable") plus the store's
status; 200 only when the renderer is ok. /readyz: ready for traffic = renderer ok AND store reachable
(a Kubernetes readiness probe). /livez: the process answers (a liveness probe; never restarts a replica
for a store outage it cannot fix).
"""

from __future__ import annotations

from typing import Literal

from fastapi import APIRouter, Request
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, Field

from server.api.deps import RenderDep, SettingsDep

router = APIRouter(tags=["health"])


class Healthy(BaseModel):
    model_config = ConfigDict(extra="allow")

    status: Literal["ok"] = Field(description="the GL context is up")
    gl_renderer: str = Field(description="GL_RENDERER of the context (llvmpipe, or the GPU's name)")
    gl_version: str = Field(description="GL_VERSION of the context")
    gl_restarts: int = Field(description="extension: GL contexts rebuilt after faults since start")
    render_queue_size: int = Field(description="extension: renders a client may have in flight before 503s")
    march: Literal["fragment", "compute"] = Field(description="extension: the ray march's shader stage on "
                                                  "this host (VOXCAST_MARCH): one fragment or one compute "
                                                  "invocation per pixel")
    store: dict = Field(description="extension: the volume store's backend and whether it can be reached")


class Unhealthy(BaseModel):
    model_config = ConfigDict(extra="allow")

    status: str = Field(description="degraded: the GL context is being rebuilt after a fault; unavailable: "
                        "there is none")
    detail: str = Field(description="why")


class Ready(BaseModel):
    status: Literal["ready"] = Field(description="renderer up and store reachable")


class NotReady(BaseModel):
    status: Literal["not ready"] = Field(description="the service should get no traffic now")
    detail: str = Field(description="which part is not ready, and why")


class Alive(BaseModel):
    status: Literal["alive"] = Field(description="the process answers")


@router.get("/healthz", summary="Service health, the GL renderer in use and the store",
            responses={200: {"model": Healthy, "description": "the renderer is up"},
                       503: {"model": Unhealthy, "description": "degraded or unavailable renderer; `detail` "
                             "says why"}})
async def healthz(renderer: RenderDep, settings: SettingsDep, request: Request):
    stats, store = await renderer.stats(), request.app.state.store.status()  # the GL thread's last snapshot
    if stats.status == "ok":
        # render_queue_size (an extension): how many renders a client may have in flight before 503s
        return {"status": "ok", **stats.gl, "gl_restarts": stats.restarts,
                "render_queue_size": settings.render_queue_size, "march": stats.renderer.march,
                "store": store}
    return JSONResponse({"status": stats.status, "detail": stats.detail, **stats.gl, "store": store},
                        status_code=503)


@router.get("/readyz", summary="Ready for traffic: renderer up and store reachable",
            responses={200: {"model": Ready, "description": "ready"},
                       503: {"model": NotReady, "description": "not ready (with Retry-After); `detail` says "
                             "which part is not"}})
async def readyz(renderer: RenderDep, request: Request):
    stats, store = await renderer.stats(), request.app.state.store.status()
    faults = []
    if stats.status != "ok":
        faults.append(f"renderer {stats.status}: {stats.detail}")
    if not store["reachable"]:
        faults.append(f"store unreachable: {store.get('detail', '')}")
    if faults:
        return JSONResponse({"status": "not ready", "detail": "; ".join(faults)}, status_code=503,
                            headers={"Retry-After": "2"})
    return {"status": "ready"}


@router.get("/livez", summary="The process answers",
            responses={200: {"model": Alive, "description": "alive"}})
async def livez():
    return {"status": "alive"}
