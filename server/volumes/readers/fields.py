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


TIME_UNIT_S = {"s": 1.0, "sec": 1.0, "second": 1.0, "seconds": 1.0, "ms": 1e-3, "msec": 1e-3, "us": 1e-6,
               "usec": 1e-6}


def interval_seconds(value, unit: str | None) -> float | None:
    """Seconds between frames from a file's step and its time unit; None unless both are known and sane."""
    scale = TIME_UNIT_S.get(str(unit or "").strip().lower())
    try:
        step = float(value)
    except (TypeError, ValueError):
        return None
    if scale is None or not np.isfinite(step) or step <= 0:
        return None
    return step * scale


def int_field(fields: dict[str, str], name: str) -> int | None:
    raw = fields.get(name)
    if raw is None or raw == "":
        return None
    try:
        return int(raw)
    except ValueError:
        raise InvalidRequest(f"{name} must be an integer; got {raw[:60]!r}") from None


def bool_field(fields: dict[str, str], name: str) -> bool:
    """A true/false form field (absent: false)."""
    raw = (fields.get(name) or "").strip().lower()
    if raw in ("", "false", "0", "no"):
        return False
    if raw in ("true", "1", "yes"):
        return True
    raise InvalidRequest(f"{name} must be true or false; got {raw[:60]!r}")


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
            "stores orthonormal directions only and will not silently orthogonalise: resample the volume "
            "first"
        )
    return spacing.tolist(), d.tolist()


def float_field(fields: dict[str, str], name: str) -> float | None:
    """A positive finite number, or None when the field is absent."""
    raw = fields.get(name)
    if raw is None or raw == "":
        return None
    try:
        value = float(json.loads(raw))
    except (json.JSONDecodeError, TypeError, ValueError):
        raise InvalidRequest(f"{name} must be a number; got {raw[:60]!r}") from None
    if not np.isfinite(value) or value <= 0:
        raise InvalidRequest(f"{name} must be finite and > 0; got {raw[:60]!r}")
    return value


def planar_spacing(fields: dict[str, str], default: list) -> list[float]:
    """[dx, dy, dz] for images: `pixel_spacing` (mm, one number or [dx, dy]) or `ppi`, and `slice_spacing`.

    Whatever is not given comes from `default` (the `spacing` field, else 1s).
    """
    spacing = [float(v) for v in default]
    raw = fields.get("pixel_spacing")
    ppi = float_field(fields, "ppi")
    if raw not in (None, "") and ppi is not None:
        raise InvalidRequest("give either pixel_spacing (mm) or ppi (pixels per inch), not both")
    if raw not in (None, ""):
        value = json_field(fields, "pixel_spacing")
        pair = value if isinstance(value, list) else [value, value]
        try:
            dx, dy = (float(v) for v in pair)
        except (TypeError, ValueError):
            raise InvalidRequest(
                f"pixel_spacing must be one number or [dx, dy] in mm; got {raw[:60]!r}"
            ) from None
        if not (np.isfinite([dx, dy]).all() and dx > 0 and dy > 0):
            raise InvalidRequest(f"pixel_spacing must be finite and > 0; got {raw[:60]!r}")
        spacing[0], spacing[1] = dx, dy
    elif ppi is not None:
        spacing[0] = spacing[1] = 25.4 / ppi
    dz = float_field(fields, "slice_spacing")
    if dz is not None:
        spacing[2] = dz
    return spacing


def check_claim(n_samples: int, stored_itemsize: int, max_bytes: int | None, what: str) -> None:
    """Refuse (413) data whose header claims more than the stored-size limit, before allocating it."""
    from server.errors import VolumeTooLarge

    claimed = int(n_samples) * int(stored_itemsize)
    if max_bytes is not None and claimed > max_bytes:
        raise VolumeTooLarge(
            f"the {what} claims {n_samples} samples ({claimed} bytes stored), over the limit of {max_bytes} "
            f"bytes (VOXCAST_MAX_VOLUME_BYTES)"
        )


def stored_itemsize(dtype: np.dtype) -> int:
    """Bytes per sample once stored: 64-bit floats and 32-bit integers become float32."""
    dtype = np.dtype(dtype)
    return 4 if dtype.itemsize > 4 or (dtype.kind in "iu" and dtype.itemsize == 4) else dtype.itemsize


LPS_TO_RAS = np.diag([-1.0, -1.0, 1.0])


def lps_to_ras(origin, direction) -> tuple[list, list]:
    """Origin and direction (columns = axes) from an LPS world to RAS: x and y change sign."""
    return (LPS_TO_RAS @ np.asarray(origin, dtype=np.float64)).tolist(), (
        LPS_TO_RAS @ np.asarray(direction, dtype=np.float64)
    ).tolist()


def pick_index(fields: dict[str, str], count: int, what: str) -> int | None:
    """The `index` field for a file holding `count` volumes: that one volume; None (without the field) when
    there are several: every frame is kept (contract v2). A single volume needs no index."""
    index = int_field(fields, "index")
    if index is None:
        return 0 if count == 1 else None
    if not 0 <= index < count:
        raise InvalidRequest(
            f"index must be in [0, {count - 1}] (the {what} holds {count} volumes); got {index}"
        )
    return index
