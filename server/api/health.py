"""Liveness and renderer identity."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import JSONResponse

from server.api.deps import GLDep

router = APIRouter(tags=["health"])


@router.get("/healthz", summary="Service health and the GL renderer in use")
async def healthz(gl: GLDep):
    if gl.ctx is None or gl.error:
        return JSONResponse({"status": "degraded", "detail": gl.error or "GL context not up"}, status_code=503)
    return {"status": "ok", **gl.info}
