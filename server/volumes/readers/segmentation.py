"""3D Slicer segmentations (.seg.nrrd): a NRRD label map whose header names its segments.

The data and geometry are read as any NRRD (nrrd.py). Slicer writes one group of `key:=value` fields per
segment i: `Segment{i}_Name`, `Segment{i}_Color` (three numbers in [0, 1]), `Segment{i}_LabelValue` (the
label the segment's voxels hold) and `Segment{i}_Layer`. Segments that overlap are stored in separate
layers: a 4-D file whose extra axis (kind `list`) is the layer, each layer numbering its labels on its own
(two layers may both use label 1). Files from before Slicer 4.11 have no `LabelValue`: each segment is its
own layer holding 1.

- With the `index` field, that layer is the label volume and only its segments are listed.
- Without it, every layer's segments are read and the layers become ONE 3-D label volume, their union:
  a voxel takes the label of the one layer where it is non-zero. Layer 0 keeps its labels; a later
  layer's label already taken by an earlier layer is given the next free value (the segment's listed
  `label` is the value in the stored volume; its `name` and `color` say which it is). Where the layers
  overlap (a voxel non-zero in two of them, the reason Slicer made layers) one label volume cannot hold
  them: 422 naming the layers, how many voxels overlap, and `index` to upload one layer at a time.

The upload is a label volume (metadata `is_labels: true`) with `segments`: `[{"label", "name", "color"}]`.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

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


def _groups(header: dict) -> dict[int, dict[str, str]]:
    groups: dict[int, dict[str, str]] = {}
    for key, value in header.items():
        m = SEGMENT_KEY.match(str(key))
        if m:
            groups.setdefault(int(m.group(1)), {})[m.group(2)] = value
    return groups


def segments_from_header(header: dict, layer: int | None) -> list[dict]:
    """The segments a Slicer header lists, in segment order; only those of `layer` when it is given. Each
    also says its layer (`_layer`, dropped before the metadata)."""
    groups = _groups(header)
    out = []
    for i in sorted(groups):
        g = groups[i]
        seg_layer = _int(g.get("Layer"), f"Segment{i}_Layer", 0)
        if layer is not None and seg_layer != layer:
            continue
        name = g.get("Name")
        out.append({
            "label": _int(g.get("LabelValue"), f"Segment{i}_LabelValue", 1),
            "name": None if name is None else str(name)[:MAX_NAME],
            "color": _color(g.get("Color"), f"Segment{i}_Color"),
            "_layer": seg_layer,
        })
    return out


def _names(segments: list[dict], layer: int) -> str:
    names = [str(s["name"] or f"label {s['label']}") for s in segments if s["_layer"] == layer]
    return ", ".join(names[:6]) + (", ..." if len(names) > 6 else "") if names else "no listed segment"


def merge_layers(data: np.ndarray, segments: list[dict]) -> tuple[np.ndarray, list[dict]]:
    """Layers (L, nz, ny, nx) -> one label volume (nz, ny, nx) and the segments relabelled into it (module
    docstring). InvalidRequest (422) when two layers are non-zero at a voxel."""
    nonzero = data != 0
    count = nonzero.sum(axis=0, dtype=np.int64)
    overlap = int((count > 1).sum())
    if overlap:
        layers = sorted({int(v) for v in np.flatnonzero(nonzero[:, count > 1].any(axis=1))})
        which = "; ".join(f"layer {n}: {_names(segments, n)}" for n in layers)
        raise InvalidRequest(
            f"the .seg.nrrd's layers {layers} overlap at {overlap} voxels ({which}): one label volume "
            f"cannot hold overlapping segments; upload one layer at a time with the field index in "
            f"[0, {data.shape[0] - 1}] (each upload a label volume of that layer's segments)"
        )
    taken: set[int] = set()
    maps: list[dict[int, int]] = []
    for n in range(data.shape[0]):
        present = {int(v) for v in np.unique(data[n]) if v != 0}
        present |= {int(s["label"]) for s in segments if s["_layer"] == n and s["label"] != 0}
        mapping = {}
        for v in sorted(present):
            new = v
            if new in taken:  # the smallest value no layer so far took and this layer does not hold
                new = 1
                while new in taken or new in present:
                    new += 1
            mapping[v] = new
            taken.add(new)
        maps.append(mapping)
    top = max(taken, default=0)
    out = np.zeros(data.shape[1:], np.uint8 if top <= 255 else np.uint16 if top <= 65535 else np.int64)
    if top > 65535:
        raise InvalidRequest(f"the .seg.nrrd's layers need {top} distinct labels together; at most 65535 fit")
    for n, mapping in enumerate(maps):
        layer = data[n]
        for v, new in mapping.items():
            out[layer == v] = new
    merged = [{**s, "label": maps[s["_layer"]].get(int(s["label"]), int(s["label"]))}
              if 0 <= s["_layer"] < len(maps) else s for s in segments]
    return out, merged


@register(".seg.nrrd")
def read_seg_nrrd(path: Path, fields: dict[str, str], max_bytes: int | None) -> Loaded:
    with open(path, "rb") as fh:
        header, _ = split_header(fh)
        fh.seek(0)
        loaded = read_nrrd_file(fh, fields, max_bytes)
    layered = len(header.get("sizes", [])) == 4
    index = int_field(fields, "index")
    loaded.is_labels = True
    segments = segments_from_header(header, (index or 0) if layered and index is not None else None)
    if layered and index is None:  # every layer: their union, one 3-D label volume
        loaded.data, segments = merge_layers(np.asarray(loaded.data), segments)
        loaded.frame_interval_s = None
    loaded.segments = [{k: v for k, v in s.items() if k != "_layer"} for s in segments]
    return loaded
