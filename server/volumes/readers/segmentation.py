"""3D Slicer segmentations (.seg.nrrd): a NRRD label map whose header names its segments.

The data and geometry are read as any NRRD (nrrd.py). Slicer writes one group of `key:=value` fields per
segment i: `Segment{i}_Name`, `Segment{i}_Color` (three numbers in [0, 1]), `Segment{i}_LabelValue` (the
label the segment's voxels hold) and `Segment{i}_Layer`. Segments that overlap are stored in separate
layers: a 4-D file whose extra axis is the layer; the `index` field picks the layer, and only that
layer's segments are listed. Files from before Slicer 4.11 have no `LabelValue`: each segment is its own
layer holding 1.

The upload is a label volume (metadata `is_labels: true`) with `segments`: `[{"label", "name", "color"}]`.
"""

from __future__ import annotations

import re
from pathlib import Path

from server.errors import InvalidRequest
from server.volumes.readers import Loaded, register
from server.volumes.readers.fields import int_field
from server.volumes.readers.nrrd import read_nrrd_file, split_header

SEGMENT_KEY = re.compile(r"^Segment(\d+)_(\w+)$")
MAX_NAME = 200


def _color(raw: str | None, what: str) -> list[float] | None:
    if raw is None:
        return None
    try:
        rgb = [float(v) for v in str(raw).split()]
    except ValueError:
        raise InvalidRequest(f"{what} must be three numbers in [0, 1]; got {str(raw)[:60]!r}") from None
    if len(rgb) != 3 or not all(0.0 <= v <= 1.0 for v in rgb):
        raise InvalidRequest(f"{what} must be three numbers in [0, 1]; got {str(raw)[:60]!r}")
    return rgb


def _int(raw: str | None, what: str, default: int) -> int:
    if raw is None:
        return default
    try:
        return int(str(raw).strip())
    except ValueError:
        raise InvalidRequest(f"{what} must be an integer; got {str(raw)[:60]!r}") from None


def segments_from_header(header: dict, layer: int | None) -> list[dict]:
    """The segments a Slicer header lists, in segment order; only those of `layer` when it is given."""
    groups: dict[int, dict[str, str]] = {}
    for key, value in header.items():
        m = SEGMENT_KEY.match(str(key))
        if m:
            groups.setdefault(int(m.group(1)), {})[m.group(2)] = value
    out = []
    for i in sorted(groups):
        g = groups[i]
        if layer is not None and _int(g.get("Layer"), f"Segment{i}_Layer", 0) != layer:
            continue
        name = g.get("Name")
        out.append({
            "label": _int(g.get("LabelValue"), f"Segment{i}_LabelValue", 1),
            "name": None if name is None else str(name)[:MAX_NAME],
            "color": _color(g.get("Color"), f"Segment{i}_Color"),
        })
    return out


@register(".seg.nrrd")
def read_seg_nrrd(path: Path, fields: dict[str, str], max_bytes: int | None) -> Loaded:
    with open(path, "rb") as fh:
        header, _ = split_header(fh)
        fh.seek(0)
        loaded = read_nrrd_file(fh, fields, max_bytes)
    layered = len(header.get("sizes", [])) == 4
    loaded.is_labels = True
    loaded.segments = segments_from_header(header, (int_field(fields, "index") or 0) if layered else None)
    return loaded
