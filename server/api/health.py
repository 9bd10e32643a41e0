"""Liveness and renderer identity: "ok", "degraded" (the GL context is being rebuilt), or "unavailable"."""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import JSONResponse

from server.api.deps import GLDep

router = APIRouter(tags=["health"])


@router.get("/healthz", summary="Service health and the GL renderer in use",
            responses={503: {"description": "degraded or unavailable renderer; `detail` says why"}})
async def healthz(gl: GLDep, request: Request):
    status = gl.status
    if status == "ok":
        # render_queue_size (an extension): how many renders a client may have in flight before 503s
        return {"status": "ok", **gl.info, "gl_restarts": gl.restarts,
                "render_queue_size": request.app.state.settings.render_queue_size}
    detail = gl.degraded if status == "degraded" else (gl.error or "GL context not up")
    return JSONResponse({"status": status, "detail": detail, **gl.info}, status_code=503)
