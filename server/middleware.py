"""Cross-cutting request handling, as plain ASGI middleware: body-size limit, access log, the replica's name
on every answer (the bearer token is server/api/auth.py).

Each wraps the app once in `create_app`; none of them touches the request body beyond counting bytes.
"""

from __future__ import annotations

import json
import logging
import time

from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

access_log = logging.getLogger("voxcast.access")

async def _send_json(send: Send, status: int, detail: str, headers: dict[str, str] | None = None) -> None:
    body = json.dumps({"detail": detail}).encode()
    hdrs = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
    hdrs += [(k.lower().encode(), v.encode()) for k, v in (headers or {}).items()]
    await send({"type": "http.response.start", "status": status, "headers": hdrs})
    await send({"type": "http.response.body", "body": body})


class _TooLarge(StarletteHTTPException):
    """Raised from `receive`; an HTTPException so that body parsers pass it on instead of answering 400."""

    def __init__(self, message: str):
        super().__init__(413, detail=message, headers={"connection": "close"})


class BodyLimit:
    """413 for bodies over `limit` bytes: at once from Content-Length, else as soon as the
    stream passes it."""

    def __init__(self, app: ASGIApp, limit: int):
        self.app, self.limit = app, limit

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        message = f"the request body is over the limit of {self.limit} bytes (VOXCAST_MAX_UPLOAD_BYTES)"
        length = dict(scope["headers"]).get(b"content-length")
        if length is not None and length.isdigit() and int(length) > self.limit:
            return await _send_json(send, 413, message, {"connection": "close"})
        seen = 0
        started = False

        async def counted() -> Message:
            nonlocal seen
            msg = await receive()
            if msg["type"] == "http.request":
                seen += len(msg.get("body", b""))
                if seen > self.limit:
                    raise _TooLarge(message)
            return msg

        async def tracking_send(msg: Message) -> None:
            nonlocal started
            started = started or msg["type"] == "http.response.start"
            await send(msg)

        try:
            await self.app(scope, counted, tracking_send)
        except _TooLarge:
            if not started:
                await _send_json(send, 413, message, {"connection": "close"})


class AccessLog:
    """One structured (JSON) log line per request: method, path, status, duration, response bytes."""

    def __init__(self, app: ASGIApp, observe=None):
        self.app, self.observe = app, observe

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        t0 = time.perf_counter()
        status, nbytes = 500, 0

        async def logging_send(msg: Message) -> None:
            nonlocal status, nbytes
            if msg["type"] == "http.response.start":
                status = msg["status"]
            elif msg["type"] == "http.response.body":
                nbytes += len(msg.get("body", b""))
            await send(msg)

        try:
            await self.app(scope, receive, logging_send)
        finally:
            dur = time.perf_counter() - t0
            route = scope.get("route")
            template = getattr(route, "path", None) or "unmatched"
            access_log.info(json.dumps({
                "method": scope.get("method"), "path": scope.get("path"), "route": template,
                "status": status, "ms": round(dur * 1000, 2), "bytes": nbytes,
            }))
            if self.observe is not None:
                self.observe(scope.get("method"), template, status, dur)


class ReplicaHeader:
    """`X-Voxcast-Replica: <name>` on every response, so a client behind a balancer sees who answered."""

    def __init__(self, app: ASGIApp, name: str):
        self.app, self.header = app, (b"x-voxcast-replica", name.encode("latin-1", "replace"))

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            return await self.app(scope, receive, send)

        async def named_send(msg: Message) -> None:
            if msg["type"] == "http.response.start":
                msg = {**msg, "headers": [*msg.get("headers", []), self.header]}
            await send(msg)

        await self.app(scope, receive, named_send)
