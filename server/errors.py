"""Domain errors, raised where a fault is found: plain Python, no web framework.

Every message names what was wrong and what is allowed, so that a person can act on it. Each class
carries the status code a client will see (`status`, a plain int, so a test of a reader can say "this is
a 422" without a web framework); turning an error into a response (body, headers, handlers) is the API
layer's job, in server/api/errors.py.
"""

from __future__ import annotations


class VoxcastError(Exception):
    """A fault the caller can act on; `message` says what was wrong and what is allowed."""

    status = 400

    def __init__(self, message: str):
        super().__init__(message)
        self.message = message


class BadRequest(VoxcastError):
    """The request cannot be read: a malformed file, a missing file name, a damaged archive."""

    status = 400


class Unauthorized(VoxcastError):
    """The request lacks the service's bearer token."""

    status = 401


class VolumeNotFound(VoxcastError):
    status = 404

    def __init__(self, volume_id: str):
        super().__init__(f"no volume with id {volume_id!r}; GET /volumes lists the stored volumes")
        self.volume_id = volume_id


class VolumeTooLarge(VoxcastError):
    """Over a size limit: the upload, the stored volume, the GPU budget or the GPU's texture size."""

    status = 413


class UnsupportedFormat(VoxcastError):
    """A file format (or a variant of one) the readers do not handle."""

    status = 415


class InvalidVolume(VoxcastError):
    """The uploaded data or its geometry breaks the contract (dtype, shape, spacing, direction, values)."""

    status = 422


class InvalidRequest(VoxcastError):
    """A field is out of range or missing (the message names the field and the allowed range)."""

    status = 422


class RendererBusy(VoxcastError):
    """The render queue is full; `retry_after_s` says when trying again makes sense."""

    status = 503

    def __init__(self, message: str, retry_after_s: int = 1):
        super().__init__(message)
        self.retry_after_s = retry_after_s


class RendererUnavailable(VoxcastError):
    """No GL context (start failed, or it is being rebuilt); a client may retry."""

    status = 503


class StoreUnavailable(VoxcastError):
    """The object store cannot be reached (or refuses): try again later, the service resumes by itself."""

    status = 503

    def __init__(self, message: str, retry_after_s: int = 2):
        super().__init__(message)
        self.retry_after_s = retry_after_s


class InsufficientStorage(VoxcastError):
    """The data directory's disk is full."""

    status = 507
