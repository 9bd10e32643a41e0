"""voxcast.client: a Python client for the voxcast volume-rendering service, and a Jupyter widget.

    from voxcast.client import Client
    with Client("http://127.0.0.1:8000") as c:
        vol = c.upload(array, spacing=[1, 1, 2], name="ct")
        frame = c.render(vol, c.scene(vol, preset="ct-bone"))   # a PIL image
        c.turntable(vol, c.scene(vol, preset="ct-bone"), path="spin.mp4")

Needs only httpx, NumPy and pydantic (no GL, no web framework); images, NIfTI, movies and the widget use
the extras `image`, `nifti`, `movie` and `widget` (`all` for everything). `Viewer` (the widget) is
imported on first use, so the client works where anywidget is not installed.
"""

from voxcast.client._calls import Histogram, Pick
from voxcast.client.client import AsyncClient, Client
from voxcast.client.errors import (
    BadRequest,
    InsufficientStorage,
    InvalidRequest,
    NotFound,
    PayloadTooLarge,
    ServerError,
    ServiceUnavailable,
    Unauthorized,
    UnsupportedFormat,
    VoxcastError,
)
from voxcast.client.presets import Preset
from voxcast.client.scene import (
    Camera,
    ClipPlane,
    Crop,
    Labels,
    Light,
    Scene,
    Segment,
    Shading,
    TransferFunction,
)
from voxcast.client.volume import Volume, orbit_camera, orbit_path

__all__ = [
    "AsyncClient",
    "BadRequest",
    "Camera",
    "Client",
    "ClipPlane",
    "Crop",
    "Histogram",
    "InsufficientStorage",
    "InvalidRequest",
    "Labels",
    "Light",
    "NotFound",
    "PayloadTooLarge",
    "Pick",
    "Preset",
    "Scene",
    "Segment",
    "ServerError",
    "ServiceUnavailable",
    "Shading",
    "TransferFunction",
    "Unauthorized",
    "UnsupportedFormat",
    "Viewer",
    "Volume",
    "VoxcastError",
    "orbit_camera",
    "orbit_path",
]


def __getattr__(name: str):
    if name == "Viewer":
        try:
            from voxcast.client.widget import Viewer
        except ImportError as e:
            raise ImportError(
                f"the Jupyter widget needs anywidget: pip install 'voxcast-client[widget]' ({e})"
            ) from e
        return Viewer
    raise AttributeError(f"module 'voxcast.client' has no attribute {name!r}")
