"""Bearer-token access (`VOXCAST_TOKEN`) with FastAPI's HTTPBearer scheme, so the OpenAPI
document declares it.

`create_app` includes the routers of `/volumes*` and `/metrics` through `protect`: with a token configured
they depend on `TokenCheck`; `/healthz`, the page and `/docs` stay open, and with no token nothing asks for
one (nor does the OpenAPI document say it would). A missing or wrong token is `Unauthorized`: 401
`{"detail": ...}` with `WWW-Authenticate: Bearer` (server/api/errors.py).

FastAPI reads a request's body (JSON into memory, multipart onto disk) before it runs dependencies, so the
dependency alone would let a stranger push a body of up to VOXCAST_MAX_UPLOAD_BYTES into the service
before hearing 401. `RefuseBeforeBody` answers such requests from their headers, with the same scheme and
check, for exactly the routes that depend on it.
"""

from __future__ import annotations

import hmac

from fastapi import APIRouter, FastAPI, Request, Security
from fastapi.routing import APIRoute
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from starlette.routing import Match
from starlette.types import ASGIApp, Receive, Scope, Send

from server.api.errors import error_response
from server.errors import Unauthorized

MESSAGE = "this service needs a bearer token: send 'Authorization: Bearer <token>'"

bearer = HTTPBearer(auto_error=False, description="the token the service was started with (VOXCAST_TOKEN)")


class TokenCheck:
    """The dependency: the request's bearer credentials must equal the token (constant-time compare)."""

    def __init__(self, token: str):
        self.token = token.encode()

    def accepts(self, credentials: HTTPAuthorizationCredentials | None) -> bool:
        return credentials is not None and hmac.compare_digest(credentials.credentials.encode(), self.token)

    async def __call__(self, credentials: HTTPAuthorizationCredentials | None = Security(bearer)) -> None:
        if not self.accepts(credentials):
            raise Unauthorized(MESSAGE)


def protect(app: FastAPI, routers: list[APIRouter], token: str | None) -> None:
    """Include `routers` in `app`; with a token, every route of theirs asks for it, body or not."""
    check = TokenCheck(token) if token else None
    for router in routers:
        app.include_router(router, dependencies=[Security(check)] if check else [])
    if check:
        routes = [route for router in routers for route in router.routes if isinstance(route, APIRoute)]
        app.add_middleware(RefuseBeforeBody, routes=routes, check=check)


class RefuseBeforeBody:
    """ASGI middleware: 401 from the headers alone for a request with a body to one of `routes`."""

    def __init__(self, app: ASGIApp, routes: list[APIRoute], check: TokenCheck):
        self.app, self.routes, self.check = app, routes, check

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if (scope["type"] == "http" and _has_body(scope)
                and any(route.matches(scope)[0] != Match.NONE for route in self.routes)
                and not self.check.accepts(await bearer(Request(scope)))):
            return await error_response(Unauthorized(MESSAGE))(scope, receive, send)
        await self.app(scope, receive, send)


def _has_body(scope: Scope) -> bool:
    headers = dict(scope["headers"])
    return headers.get(b"content-length", b"0") != b"0" or b"transfer-encoding" in headers
