"""Liveness and renderer identity: "ok", "degraded" (the GL context is being rebuilt), or "unavailable"."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import JSONResponse

from server.api.deps import GLDep

router = APIRouter(tags=["health"])


@router.get("/healthz", summary="Service health and the GL renderer in use",
            responses={503: {"description": "degraded or unavailable renderer; `detail` says why"}})
async def healthz(gl: GLDep):
    status = gl.status
    if status == "ok":
        return {"status": "ok", **gl.info, "gl_restarts": gl.restarts}
    detail = gl.degraded if status == "degraded" else (gl.error or "GL context not up")
    return JSONResponse({"status": status, "detail": detail, **gl.info}, status_code=503)
