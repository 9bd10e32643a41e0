"""Domain errors, raised where a fault is found, and the one place that maps them to HTTP statuses.

Every message names what was wrong and what is allowed, so that a person can act on it.
"""

from __future__ import annotations

import logging

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

log = logging.getLogger("voxcast")


class VoxcastError(Exception):
    status = 400
    headers: dict[str, str] | None = None

    def __init__(self, message: str):
        super().__init__(message)
        self.message = message


class BadRequest(VoxcastError):
    status = 400


class Unauthorized(VoxcastError):
    status = 401
    headers = {"WWW-Authenticate": "Bearer"}


class VolumeNotFound(VoxcastError):
    status = 404

    def __init__(self, volume_id: str):
        super().__init__(f"no volume with id {volume_id!r}; GET /volumes lists the stored volumes")


class VolumeTooLarge(VoxcastError):
    status = 413


class UnsupportedFormat(VoxcastError):
    status = 415


class InvalidVolume(VoxcastError):
    """The uploaded data or its geometry breaks the contract (dtype, shape, spacing, direction, values)."""

    status = 422


class InvalidRequest(VoxcastError):
    """A field is out of range or missing (the message names the field and the allowed range)."""

    status = 422


class RendererBusy(VoxcastError):
    status = 503

    def __init__(self, message: str, retry_after_s: int = 1):
        super().__init__(message)
        self.headers = {"Retry-After": str(retry_after_s)}


class RendererUnavailable(VoxcastError):
    status = 503


class InsufficientStorage(VoxcastError):
    status = 507


def _field_path(loc: tuple) -> str:
    parts = [str(p) for p in loc if p not in ("body", "query", "path", "form")]
    out = ""
    for p in parts:
        out += f"[{p}]" if p.isdigit() else (f".{p}" if out else p)
    return out or "body"


def describe_validation_error(errors: list[dict]) -> str:
    """Turn pydantic's error list into one sentence per fault: `field: what is wrong (got value)`."""
    msgs = []
    for e in errors[:10]:
        where = _field_path(tuple(e.get("loc", ())))
        msg = e.get("msg", "invalid")
        if e.get("type") == "json_invalid":
            msgs.append(f"the body is not valid JSON: {e.get('ctx', {}).get('error', msg)}")
            continue
        got = e.get("input")
        shown = "" if e.get("type") == "missing" or isinstance(got, dict) else f" (got {got!r:.60})"
        msgs.append(f"{where}: {msg}{shown}")
    if len(errors) > 10:
        msgs.append(f"... and {len(errors) - 10} more")
    return "; ".join(msgs)


def install_handlers(app: FastAPI) -> None:
    @app.exception_handler(VoxcastError)
    async def _domain(_: Request, exc: VoxcastError):
        return JSONResponse({"detail": exc.message}, status_code=exc.status, headers=exc.headers)

    @app.exception_handler(RequestValidationError)
    async def _validation(_: Request, exc: RequestValidationError):
        return JSONResponse({"detail": describe_validation_error(list(exc.errors()))}, status_code=422)

    @app.exception_handler(StarletteHTTPException)
    async def _http(_: Request, exc: StarletteHTTPException):
        detail = exc.detail if isinstance(exc.detail, str) else str(exc.detail)
        return JSONResponse({"detail": detail}, status_code=exc.status_code, headers=exc.headers)

    @app.exception_handler(Exception)
    async def _bug(request: Request, exc: Exception):
        # A 5xx is a bug: log it with its trace, answer without internals.
        log.exception("unhandled error on %s %s", request.method, request.url.path)
        return JSONResponse({"detail": "internal error; the service log has the details"}, status_code=500)
