"""A stored volume's metadata, its world geometry, and cameras placed around it.

Geometry follows the contract: sample (i, j, k) lies at `origin + D @ (spacing * [i, j, k])`, `direction`
arrives as 3 rows (direction[r][c] is component r of index axis c), and the rendered domain is the box of
the sample positions, [0, n - 1] per index axis. The cameras frame that box the way the web page does:
from anterior (+y, azimuth 90 degrees) towards its centre, up = +z (superior), far enough that the box's
bounding sphere fits the field of view.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
from pydantic import BaseModel, ConfigDict

from voxcast.client.scene import Camera


class Volume(BaseModel):
    """`GET /volumes/{id}`; fields the service adds beyond the contract are kept as extras."""

    model_config = ConfigDict(extra="allow", frozen=True)

    id: str
    name: str
    dims: list[int]
    dtype: str
    spacing: list[float]
    origin: list[float]
    direction: list[list[float]]
    range: list[float]
    bytes: int
    frames: int = 1

    def index_to_world(self, ijk) -> np.ndarray:
        """World points of continuous indices: `ijk` of shape (..., 3) -> (..., 3)."""
        ijk = np.asarray(ijk, dtype=np.float64)
        d = np.asarray(self.direction, dtype=np.float64)
        return np.asarray(self.origin) + (ijk * np.asarray(self.spacing)) @ d.T

    def world_corners(self) -> np.ndarray:
        """The 8 world corners of the rendered domain, shape (8, 3)."""
        ends = [(0, n - 1) for n in self.dims]
        return self.index_to_world(list(itertools.product(*ends)))

    def world_box(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) of the world-axis-aligned bounding box of the domain."""
        c = self.world_corners()
        return c.min(axis=0), c.max(axis=0)

    @property
    def center(self) -> np.ndarray:
        lo, hi = self.world_box()
        return (lo + hi) / 2

    @property
    def radius(self) -> float:
        """Radius of the box's bounding sphere around `center`."""
        return float(np.max(np.linalg.norm(self.world_corners() - self.center, axis=1))) or 1.0


def orbit_camera(
    volume: Volume,
    azimuth: float = 90.0,
    elevation: float = 0.0,
    zoom: float = 1.0,
    fov_deg: float = 30.0,
    projection: str = "perspective",
) -> Camera:
    """A camera on a sphere around the volume's centre, looking at it, up = +z.

    azimuth: degrees from +x towards +y (90 = the eye on the anterior side); elevation: degrees above the
    xy plane, inside (-90, 90); zoom > 1 moves closer. At zoom 1 the bounding sphere spans about 93 % of the
    image height (the field of view is vertical). An orthographic camera gets the same framing (its height
    is the perspective view's height at the centre).
    """
    if not -90.0 < elevation < 90.0:
        raise ValueError(f"elevation must be inside (-90, 90) degrees so that up = +z works, got {elevation}")
    if not zoom > 0:
        raise ValueError(f"zoom must be > 0, got {zoom}")
    half = math.radians(fov_deg) / 2
    distance = 1.08 * volume.radius / math.sin(half) / zoom
    az, el = math.radians(azimuth), math.radians(elevation)
    eye = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    centre = volume.center
    ortho = 2 * distance * math.tan(half) if projection == "orthographic" else None
    return Camera(
        position=tuple(centre + distance * eye),
        target=tuple(centre),
        up=(0.0, 0.0, 1.0),
        fov_deg=fov_deg,
        projection=projection,
        ortho_height=ortho,
    )


def rotate_about(v: np.ndarray, axis: np.ndarray, degrees: float) -> np.ndarray:
    """Rodrigues' rotation of v about the unit vector `axis`, right-handed."""
    t = math.radians(degrees)
    return v * math.cos(t) + np.cross(axis, v) * math.sin(t) + axis * np.dot(axis, v) * (1 - math.cos(t))


def orbit_path(camera: Camera, frames: int, degrees: float = 360.0) -> list[Camera]:
    """`frames` cameras turning `camera` about its target around its own up axis, `degrees` in all; the
    last frame stops one step short of a full turn, so a looping movie has no repeated frame."""
    if frames < 1:
        raise ValueError(f"frames must be >= 1, got {frames}")
    target = np.asarray(camera.target, dtype=np.float64)
    offset = np.asarray(camera.position, dtype=np.float64) - target
    axis = np.asarray(camera.up, dtype=np.float64)
    axis = axis / np.linalg.norm(axis)
    return [
        camera.with_(position=tuple(target + rotate_about(offset, axis, degrees * n / frames)))
        for n in range(frames)
    ]
