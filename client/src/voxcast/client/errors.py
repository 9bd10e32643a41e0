"""Exceptions for the service's error answers, each carrying the service's `detail` message.

The service answers every error as JSON `{"detail": "..."}` with the status saying what kind of fault it
is; `raise_for` turns that into one exception class per status, so a script can catch `NotFound` or
`InvalidRequest` without reading numbers, and always has the message a person can act on.
"""

from __future__ import annotations

import httpx


class VoxcastError(Exception):
    """An error answer of the service: `status` (HTTP), `detail` (the service's message)."""

    def __init__(self, status: int, detail: str, response: httpx.Response | None = None):
        super().__init__(f"{status}: {detail}")
        self.status = status
        self.detail = detail
        self.response = response


class BadRequest(VoxcastError):
    """400: a damaged or truncated file."""


class Unauthorized(VoxcastError):
    """401: the service needs `Authorization: Bearer <token>` (Client(token=...))."""


class NotFound(VoxcastError):
    """404: no such volume (or endpoint)."""


class PayloadTooLarge(VoxcastError):
    """413: over a size limit of the service."""


class UnsupportedFormat(VoxcastError):
    """415: a file extension the service does not read."""


class InvalidRequest(VoxcastError):
    """422: a field out of range or missing; `detail` names it and the allowed range."""


class ServiceUnavailable(VoxcastError):
    """503: the renderer is busy or unavailable; `retry_after` is the service's Retry-After in seconds."""

    def __init__(self, status: int, detail: str, response: httpx.Response | None = None):
        super().__init__(status, detail, response)
        self.retry_after = retry_after_s(response) if response is not None else None


class InsufficientStorage(VoxcastError):
    """507: the service's disk is full."""


class ServerError(VoxcastError):
    """Any other 5xx: a bug in the service (its log has the details)."""


BY_STATUS: dict[int, type[VoxcastError]] = {
    400: BadRequest,
    401: Unauthorized,
    404: NotFound,
    413: PayloadTooLarge,
    415: UnsupportedFormat,
    422: InvalidRequest,
    503: ServiceUnavailable,
    507: InsufficientStorage,
}


def retry_after_s(response: httpx.Response) -> float | None:
    """Retry-After in seconds (the delta-seconds form the service sends), or None when absent or a date."""
    value = response.headers.get("retry-after")
    try:
        return max(0.0, float(value)) if value is not None else None
    except ValueError:
        return None


def detail_of(response: httpx.Response) -> str:
    try:
        detail = response.json().get("detail")
    except (ValueError, AttributeError):
        detail = None
    if isinstance(detail, str):
        return detail
    if isinstance(detail, list):  # a FastAPI-style list of field errors
        return "; ".join(f"{'.'.join(map(str, e.get('loc', [])))}: {e.get('msg')}" for e in detail)
    return response.text[:200] or response.reason_phrase


def raise_for(response: httpx.Response) -> None:
    if response.status_code < 400:
        return
    status = response.status_code
    cls = BY_STATUS.get(status) or (ServerError if status >= 500 else VoxcastError)
    raise cls(status, detail_of(response), response)
