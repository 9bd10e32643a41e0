"""Parsing of the upload's text fields (JSON numbers and arrays), with messages that name the field."""

from __future__ import annotations

import json

import numpy as np

from server.errors import InvalidRequest

IDENTITY = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]


def json_field(fields: dict[str, str], name: str, default=None, shape: tuple | None = None):
    raw = fields.get(name)
    if raw is None or raw == "":
        return default
    try:
        value = json.loads(raw)
    except json.JSONDecodeError:
        raise InvalidRequest(f"{name} must be JSON (for example [1, 1, 1]); got {raw[:60]!r}") from None
    if shape is not None:
        try:
            arr = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            raise InvalidRequest(f"{name} must be numbers of shape {list(shape)}; got {raw[:60]!r}") from None
        if arr.shape != shape:
            raise InvalidRequest(f"{name} must have shape {list(shape)}; got {raw[:60]!r}")
    return value


def geometry_fields(fields: dict[str, str]) -> tuple:
    """spacing, origin, direction from the form (defaults: 1s, 0s, identity), for formats without geometry."""
    return (
        json_field(fields, "spacing", [1.0, 1.0, 1.0], (3,)),
        json_field(fields, "origin", [0.0, 0.0, 0.0], (3,)),
        json_field(fields, "direction", IDENTITY, (3, 3)),
    )


def int_field(fields: dict[str, str], name: str) -> int | None:
    raw = fields.get(name)
    if raw is None or raw == "":
        return None
    try:
        return int(raw)
    except ValueError:
        raise InvalidRequest(f"{name} must be an integer; got {raw[:60]!r}") from None


def affine_to_geometry(m: np.ndarray, what: str) -> tuple[list, list]:
    """Split a 3x3 index->world matrix M = D diag(spacing) into spacing and D; refuse shear."""
    spacing = np.linalg.norm(m, axis=0)
    if np.any(spacing <= 0) or not np.all(np.isfinite(spacing)):
        raise InvalidRequest(f"the {what} has a zero or non-finite axis: {m.tolist()}")
    d = m / spacing
    err = float(np.max(np.abs(d.T @ d - np.eye(3))))
    if err > 1e-4:
        raise InvalidRequest(
            f"the {what} is sheared (its axes are not orthogonal, max |D^T D - I| = {err:.3g}); voxcast "
            f"stores orthonormal directions only and will not silently orthogonalise: resample the volume first"
        )
    return spacing.tolist(), d.tolist()
