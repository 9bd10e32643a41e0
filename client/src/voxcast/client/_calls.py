"""The endpoints as data: each function builds one request and the function that reads its answer.

`Client` and `AsyncClient` differ only in how they send a `Call` (blocking or awaited), so the request
shapes, the encoding of uploads and the decoding of frames live here once.
"""

from __future__ import annotations

import contextlib
import gzip
import io
import json
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import numpy as np
from pydantic import BaseModel

from voxcast.client.presets import Preset
from voxcast.client.scene import Scene
from voxcast.client.volume import Volume

VolumeRef = Volume | str
MAX_PICK_PIXELS = 10_000


@dataclass
class Call:
    method: str
    path: str
    parse: Callable[[httpx.Response], Any]
    params: dict | None = None
    json: Any = None
    data: dict | None = None
    # opened anew for every attempt, so a retried upload sends the whole file again
    files: Callable[[], contextlib.AbstractContextManager[dict]] | None = None

    @contextlib.contextmanager
    def open_files(self) -> Iterator[dict | None]:
        if self.files is None:
            yield None
        else:
            with self.files() as files:
                yield files

    def kwargs(self, files: dict | None) -> dict:
        return {"params": self.params, "json": self.json, "data": self.data, "files": files}


class Histogram(BaseModel):
    edges: list[float]
    counts: list[int]


class Pick(BaseModel):
    """What lies under one image point (contract v2, `POST /volumes/{id}/pick`)."""

    hit: bool
    world: tuple[float, float, float] | None = None
    distance: float | None = None
    value: float | None = None
    label: float | None = None  # the label volume's raw value there


def volume_id(volume: VolumeRef) -> str:
    return volume.id if isinstance(volume, Volume) else str(volume)


def as_scene(scene: Scene | dict) -> Scene:
    return scene if isinstance(scene, Scene) else Scene.model_validate(scene)


def _image(content: bytes):
    try:
        from PIL import Image
    except ImportError as e:  # pragma: no cover - depends on the extras installed
        raise ImportError(
            "decoding images needs Pillow: pip install 'voxcast-client[image]' "
            "(or pass raw=True for the encoded bytes)"
        ) from e
    img = Image.open(io.BytesIO(content))
    img.load()
    return img


def _npy(content: bytes) -> np.ndarray:
    return np.load(io.BytesIO(content), allow_pickle=False)


def _volume(r: httpx.Response) -> Volume:
    return Volume.model_validate(r.json())


def health() -> Call:
    return Call("GET", "/healthz", lambda r: r.json())


def volumes() -> Call:
    return Call("GET", "/volumes", lambda r: [Volume.model_validate(v) for v in r.json()])


def get(volume: VolumeRef) -> Call:
    return Call("GET", f"/volumes/{volume_id(volume)}", _volume)


def delete(volume: VolumeRef) -> Call:
    return Call("DELETE", f"/volumes/{volume_id(volume)}", lambda r: None)


def histogram(volume: VolumeRef, bins: int, frame: int | None) -> Call:
    params = {"bins": bins} | ({"frame": frame} if frame is not None else {})
    return Call(
        "GET",
        f"/volumes/{volume_id(volume)}/histogram",
        lambda r: Histogram.model_validate(r.json()),
        params=params,
    )


def probe(volume: VolumeRef, points, interpolation: str, frame: int | None) -> Call:
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    body = {"points": pts.tolist(), "interpolation": interpolation} | (
        {"frame": frame} if frame is not None else {}
    )

    def parse(r: httpx.Response) -> np.ndarray:  # null (outside the volume) -> NaN
        return np.array([np.nan if v is None else v for v in r.json()["values"]], dtype=np.float64)

    return Call("POST", f"/volumes/{volume_id(volume)}/probe", parse, json=body)


def slice_(
    volume: VolumeRef,
    axis: str,
    index: int | None,
    window: float | None,
    level: float | None,
    threshold: float | None,
    frame: int | None,
    raw: bool,
) -> Call:
    params = {
        k: v
        for k, v in dict(
            axis=axis, index=index, window=window, level=level, threshold=threshold, frame=frame
        ).items()
        if v is not None
    }
    return Call(
        "GET",
        f"/volumes/{volume_id(volume)}/slice",
        lambda r: r.content if raw else _image(r.content),
        params=params,
    )


def render(volume: VolumeRef, scene: Scene | dict, raw: bool) -> Call:
    scene = as_scene(scene)

    def parse(r: httpx.Response):
        if raw:
            return r.content
        return _npy(r.content) if scene.format == "npy" else _image(r.content)

    return Call("POST", f"/volumes/{volume_id(volume)}/render", parse, json=scene.to_json())


def pick(volume: VolumeRef, scene: Scene | dict, pixels) -> Call:
    px = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
    if not 1 <= len(px) <= MAX_PICK_PIXELS or not np.all(np.isfinite(px)):
        raise ValueError(f"pixels: 1 to {MAX_PICK_PIXELS} finite [col, row] points, got {len(px)}")
    body = {"scene": as_scene(scene).to_json(), "pixels": px.tolist()}
    return Call(
        "POST",
        f"/volumes/{volume_id(volume)}/pick",
        lambda r: [Pick.model_validate(p) for p in r.json()["picks"]],
        json=body,
    )


def presets() -> Call:
    """The list of preset files; `preset_file` reads one."""
    return Call("GET", "/presets/index.json", lambda r: list(r.json()))


def preset_file(name: str) -> Call:
    return Call("GET", f"/presets/{name}", lambda r: Preset.model_validate({"file": name, **r.json()}))


def _form(fields: dict[str, Any]) -> dict[str, str]:
    return {
        k: (json.dumps(v) if isinstance(v, (list, tuple, np.ndarray)) and not isinstance(v, str) else str(v))
        for k, v in fields.items()
        if v is not None
    }


def _listify(v):
    return np.asarray(v, dtype=np.float64).tolist() if v is not None else None


def _is_nibabel(obj) -> bool:
    return all(hasattr(obj, a) for a in ("affine", "header", "dataobj"))


def _nifti_bytes(img) -> bytes:
    import nibabel as nib

    if not isinstance(img, (nib.Nifti1Image, nib.Nifti2Image)):  # MGH, Analyze, ...: same voxels and affine
        img = nib.Nifti1Image(np.asanyarray(img.dataobj), img.affine)
    return gzip.compress(img.to_bytes(), compresslevel=1)


def upload(
    data,
    name: str | None,
    spacing: Sequence[float] | None,
    origin: Sequence[float] | None,
    direction: Sequence[Sequence[float]] | None,
    fields: dict[str, Any],
) -> Call:
    """`data`: a NumPy array of shape (nz, ny, nx) (or (frames, nz, ny, nx)), a nibabel image, or a path to
    any file the service reads (the format follows from its extension)."""
    geometry = {"spacing": _listify(spacing), "origin": _listify(origin), "direction": _listify(direction)}
    if isinstance(data, np.ndarray):
        buf = io.BytesIO()
        np.save(buf, np.ascontiguousarray(data), allow_pickle=False)
        filename, content = f"{name or 'array'}.npy", buf.getvalue()
    elif _is_nibabel(data):
        if any(v is not None for v in geometry.values()):
            raise ValueError(
                "a nibabel image carries its own geometry (its affine): "
                "leave spacing, origin and direction out"
            )
        filename, content = f"{name or 'image'}.nii.gz", _nifti_bytes(data)
    elif isinstance(data, (str, Path)):
        path = Path(data)
        if not path.is_file():
            raise FileNotFoundError(f"no such file: {path}")
        filename, content = path.name, None
    else:
        raise TypeError(f"upload takes a NumPy array, a nibabel image or a path, not {type(data).__name__}")

    @contextlib.contextmanager
    def files():
        if content is not None:
            yield {"file": (filename, content)}
        else:
            with open(path, "rb") as f:
                yield {"file": (filename, f)}

    form = _form({"name": name, **geometry, **fields})
    return Call("POST", "/volumes", _volume, data=form, files=files)
