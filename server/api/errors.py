"""The one place that turns domain errors (server/errors.py) and request-validation failures into HTTP
answers: the exception handlers, the headers a client needs, pydantic's errors as one sentence each.

Every answer is `{"detail": "<message>"}`; a 5xx other than the renderer's 503 is a bug and is logged
with its trace, answered without internals.
"""

from __future__ import annotations

import errno
import logging

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from server.errors import InsufficientStorage, RendererBusy, StoreUnavailable, Unauthorized, VoxcastError

DISK_FULL = (errno.ENOSPC, errno.EDQUOT)
SPOOL_FULL = ("the server's disk is full while receiving the request body; nothing was stored (free space "
              "or delete volumes, then send it again)")
DISK_FULL_MESSAGE = "the server's disk is full; nothing was stored (free space or delete volumes)"


def _caused_by(exc: BaseException | None, test) -> bool:
    """Whether the exception, or one in its chain of causes, passes `test`."""
    while exc is not None:
        if test(exc):
            return True
        exc = exc.__cause__ or exc.__context__
    return False


def _disk_full(exc: BaseException | None) -> bool:
    """Whether the exception is, or was caused by, a full disk (the body's spooling to a temporary file)."""
    return _caused_by(exc, lambda e: isinstance(e, OSError) and e.errno in DISK_FULL)

log = logging.getLogger("voxcast")


def http_headers(exc: VoxcastError) -> dict[str, str] | None:
    """Headers a client needs to act on the error (when to retry, how to authenticate)."""
    if isinstance(exc, (RendererBusy, StoreUnavailable)):
        return {"Retry-After": str(exc.retry_after_s)}
    if isinstance(exc, Unauthorized):
        return {"WWW-Authenticate": "Bearer"}
    return None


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


def error_response(exc: VoxcastError) -> JSONResponse:
    return JSONResponse({"detail": exc.message}, status_code=exc.status, headers=http_headers(exc))


def install_handlers(app: FastAPI) -> None:
    @app.exception_handler(VoxcastError)
    async def _domain(_: Request, exc: VoxcastError):
        return error_response(exc)

    @app.exception_handler(RequestValidationError)
    async def _validation(_: Request, exc: RequestValidationError):
        return JSONResponse({"detail": describe_validation_error(list(exc.errors()))}, status_code=422)

    @app.exception_handler(StarletteHTTPException)
    async def _http(_: Request, exc: StarletteHTTPException):
        if _disk_full(exc):  # FastAPI answers 400 for any failure parsing a form, a full disk included
            return error_response(InsufficientStorage(SPOOL_FULL))
        if _caused_by(exc, lambda e: isinstance(e, UnicodeDecodeError)):
            # a JSON body that is not even UTF-8: FastAPI says 400, the contract says 422 for invalid JSON
            return JSONResponse({"detail": "the body is not valid JSON: it is not UTF-8 text"},
                                status_code=422)
        detail = exc.detail if isinstance(exc.detail, str) else str(exc.detail)
        return JSONResponse({"detail": detail}, status_code=exc.status_code, headers=exc.headers)

    @app.exception_handler(Exception)
    async def _bug(request: Request, exc: Exception):
        if _disk_full(exc):
            return error_response(InsufficientStorage(DISK_FULL_MESSAGE))
        # A 5xx is a bug: log it with its trace, answer without internals.
        log.exception("unhandled error on %s %s", request.method, request.url.path)
        return JSONResponse({"detail": "internal error; the service log has the details"}, status_code=500)
