"""What to draw, as plain frozen dataclasses: the scene every layer below the API takes.

The API validates a request body with its pydantic models (server/api/schemas.py: ranges, types, 422
messages naming the field) and converts it ONCE into these (`Scene.to_core()` there); the camera maths,
the plan and the reference renderer read only these, so nothing below server/api/ needs pydantic, and a
script or a test can build a scene without the web framework. Field names and meanings are the HTTP
API's (docs/api.md); units are world units, values data units.

The checks here are the ones a scene must pass whoever built it (an isosurface needs its level, the
camera its height when orthographic, a transfer function sorted points); the API's models check the
same first, with the field named, so a request never reaches these with a bad value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

Vec3 = tuple[float, float, float]
Mode = Literal["composite", "mip", "minip", "average", "isosurface"]
VolumeModel = Literal["emission_absorption", "emission", "absorption"]
Interpolation = Literal["linear", "nearest"]
Quality = Literal["still", "interactive"]
ShadowMethod = Literal["ray", "volume"]
SHADOW_METHODS = ("ray", "volume")

MODES: tuple[str, ...] = ("composite", "mip", "minip", "average", "isosurface")
VOLUME_MODELS: tuple[str, ...] = ("emission_absorption", "emission", "absorption")
# `error_target` bounds: an RMSE over R, G, B, A in [0, 1]; below 1e-4 the frame's own floors (early ray
# termination, float32 arithmetic: ~3e-5 RMSE, docs/accuracy.md) leave no room for sampling error
ERROR_TARGET_MIN = 1e-4
ERROR_TARGET_MAX = 0.5
INTERPOLATIONS: tuple[str, ...] = ("linear", "nearest")


@dataclass(frozen=True)
class Camera:
    """The contract's camera (server/core/camera.py turns it into a frame)."""

    position: Vec3
    target: Vec3
    up: Vec3 = (0.0, 0.0, 1.0)
    projection: Literal["perspective", "orthographic"] = "perspective"
    fov_deg: float = 30.0
    ortho_height: float | None = None

    def __post_init__(self) -> None:
        if self.projection == "orthographic" and self.ortho_height is None:
            raise ValueError("camera.ortho_height (> 0, world units) is required for an orthographic camera")


@dataclass(frozen=True)
class TransferFunction:
    """Piecewise-linear colour [value, r, g, b] and opacity [value, alpha] points, in value order."""

    color: tuple[tuple[float, float, float, float], ...]
    opacity: tuple[tuple[float, float], ...]
    unit_distance: float = 1.0

    def __post_init__(self) -> None:
        for name, points in (("color", self.color), ("opacity", self.opacity)):
            if not points:
                raise ValueError(f"transfer_function.{name} needs at least one point")
            if any(b[0] < a[0] for a, b in zip(points, points[1:])):
                raise ValueError(f"transfer_function.{name} points must be in non-decreasing value order")


@dataclass(frozen=True)
class Shading:
    """Blinn-Phong with the headlight (reference_tf.shade has the formula)."""

    ambient: float = 0.2
    diffuse: float = 0.7
    specular: float = 0.2
    shininess: float = 20.0


@dataclass(frozen=True)
class Light:
    """A directional light travelling along `direction` (world, non-zero; v2 `light`); `shadows` multiplies
    the diffuse and specular terms by the light's transmittance (composite) or visibility (isosurface)."""

    direction: Vec3
    shadows: bool = False

    def __post_init__(self) -> None:
        if not all(math.isfinite(c) for c in self.direction) or not any(self.direction):
            raise ValueError("light.direction must be a finite, non-zero world vector [x, y, z]")


@dataclass(frozen=True)
class Crop:
    """Keep the box [min, max] of the rendered volume's continuous index space (v2 `crop`)."""

    min: Vec3
    max: Vec3


@dataclass(frozen=True)
class ClipPlane:
    """Keep the closed half-space (p - point) . normal >= 0, world coordinates (v2 `clip_planes`)."""

    point: Vec3
    normal: Vec3


@dataclass(frozen=True)
class Segment:
    """A label's look: opacity 0 masks its points out of the domain; > 0 replaces the TF's colour, alpha."""

    label: int
    color: Vec3
    opacity: float


@dataclass(frozen=True)
class Labels:
    """A label volume drawn with the volume (v2 `labels`): its nearest sample's label at each world point."""

    volume_id: str
    segments: tuple[Segment, ...]
    frame: int = 0

    def __post_init__(self) -> None:
        labels = [s.label for s in self.segments]
        if not labels or len(set(labels)) != len(labels):
            raise ValueError("labels.segments needs 1 or more segments with distinct labels")


@dataclass(frozen=True)
class Scene:
    """One frame to render. `None` fields mean "the service's default" (chosen in server/render/plan.py)."""

    camera: Camera
    transfer_function: TransferFunction
    width: int = 512
    height: int = 512
    mode: Mode = "composite"
    volume_model: VolumeModel = "emission_absorption"
    interpolation: Interpolation = "linear"
    sample_distance: float | None = None
    shading: Shading | None = None
    iso_value: float | None = None
    samples_per_pixel: int = 1
    background: Vec3 = (0.0, 0.0, 0.0)
    preintegration: bool | None = None
    jitter: bool | None = None
    quality: Quality = "still"
    resolution_scale: float | None = None
    frame: int = 0  # which frame of a 4-D volume is drawn (Volume.at_frame picks its data)
    # v2: the domain restriction, gradient opacity and a segmentation; all off by default
    crop: Crop | None = None
    clip_planes: tuple[ClipPlane, ...] = ()
    gradient_opacity: tuple[tuple[float, float], ...] | None = None  # [g, factor] points, g non-decreasing
    labels: Labels | None = None
    light: Light | None = None  # v2: a directional light (None: the v1 headlight L = V = H = -forward)
    estimate_error: bool = False  # v2: the response carries this frame's estimated error (error_estimate.py)
    error_target: float | None = None  # extension: the RMSE the frame's sampling should stay under; the
    # step is then chosen per brick (server/core/adaptive.py) where the sample distance is left to the service
    shadow_method: ShadowMethod = "ray"  # extension: a shadowed composite's T_L from a shadow ray per shaded
    # sample (exact), or from the cached light-transmittance volume (server/render/light_volume.py)

    @property
    def restricts_domain(self) -> bool:
        """Whether the domain is less than the volume's box (crop, clip planes or a mask)."""
        masks = self.labels is not None and any(s.opacity == 0 for s in self.labels.segments)
        return self.crop is not None or bool(self.clip_planes) or masks

    @property
    def casts_shadows(self) -> bool:
        """Whether shading takes the light's transmittance (composite) or visibility (isosurface)."""
        return (self.light is not None and self.light.shadows and self.shading is not None
                and self.mode in ("composite", "isosurface"))

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {', '.join(MODES)}; got {self.mode!r}")
        if self.volume_model not in VOLUME_MODELS:
            raise ValueError(f"volume_model must be one of {', '.join(VOLUME_MODELS)}; got "
                             f"{self.volume_model!r}")
        if self.interpolation not in INTERPOLATIONS:
            raise ValueError(f"interpolation must be one of {', '.join(INTERPOLATIONS)}")
        if self.shadow_method not in SHADOW_METHODS:
            raise ValueError(f"shadow_method must be one of {', '.join(SHADOW_METHODS)}; "
                             f"got {self.shadow_method!r}")
        if self.mode == "isosurface" and self.iso_value is None:
            raise ValueError("iso_value is required when mode is 'isosurface'")
        if self.gradient_opacity is not None and (
            not self.gradient_opacity
            or any(b[0] < a[0] for a, b in zip(self.gradient_opacity, self.gradient_opacity[1:]))
        ):
            raise ValueError("gradient_opacity needs 1 or more [g, factor] points in non-decreasing g order")
        if (self.light is not None and self.light.shadows and self.shading is None
                and self.mode in ("composite", "isosurface")):
            raise ValueError("light.shadows needs shading in composite and isosurface modes; shading is null")
        if len(self.clip_planes) > 6 or any(not any(p.normal) for p in self.clip_planes):
            raise ValueError("clip_planes: at most 6 planes, each with a non-zero normal")
        if self.error_target is not None and not ERROR_TARGET_MIN <= self.error_target <= ERROR_TARGET_MAX:
            raise ValueError(f"error_target must be in [{ERROR_TARGET_MIN:g}, {ERROR_TARGET_MAX:g}] (an RMSE "
                             f"of values in [0, 1]); got {self.error_target!r}")
        if self.width < 1 or self.height < 1 or self.samples_per_pixel < 1:
            raise ValueError("width, height and samples_per_pixel must be >= 1")
