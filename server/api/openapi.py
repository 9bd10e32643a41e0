"""The OpenAPI document as the service really answers: FastAPI's own, less its list-shaped 422 body.

FastAPI adds a 422 "Validation Error" with its `HTTPValidationError` body (a list of pydantic errors) to
every operation with parameters. voxcast's 422 body is `{"detail": str}` (server/api/errors.py), declared
by each operation that can answer it (schemas.error_responses); the automatic one is dropped, and with it
the two schemas only it used, so that the document never promises a body the service does not send.
Likewise the 401 each protected operation declares is listed only when the service has a token.
"""

from __future__ import annotations

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi

AUTOMATIC = "#/components/schemas/HTTPValidationError"


def install(app: FastAPI, token_required: bool) -> None:
    def openapi() -> dict:
        if app.openapi_schema is None:
            doc = get_openapi(title=app.title, version=app.version, description=app.description,
                              routes=app.routes)  # fmt: skip
            for ops in doc.get("paths", {}).values():
                for op in ops.values():
                    body = (op.get("responses", {}).get("422", {}).get("content", {})
                            .get("application/json", {}))
                    if body.get("schema", {}).get("$ref") == AUTOMATIC:
                        del op["responses"]["422"]
                    if not token_required:
                        op.get("responses", {}).pop("401", None)
            for name in ("HTTPValidationError", "ValidationError"):
                doc.get("components", {}).get("schemas", {}).pop(name, None)
            app.openapi_schema = doc
        return app.openapi_schema

    app.openapi = openapi
