"""Typed scene objects: the render request of the voxcast HTTP contract, checked before it is sent.

The models mirror the service's own (`server/api/schemas.py` in the voxcast repository: the same field
names, defaults and limits, the same camera and transfer-function checks), so a scene that validates here
is one the service accepts, and a bad one fails on the laptop with pydantic's message naming the field.
The client cannot import the service, which needs GL; a test in the service's repository compares the two
sets of models on the same cases. Unlike the service, unknown fields are refused: a misspelt field would
otherwise be ignored there without a word.

The contract's v2 fields (crop, clip planes, gradient opacity, labels, light, frame, error estimate) are
here too, defaulting to None, and None fields are left out of the JSON: a scene that does not use them is
the exact v1 request.

Every model is immutable; `with_(...)` returns a validated copy with some fields changed.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

Finite = Annotated[float, Field(allow_inf_nan=False)]
Unit = Annotated[float, Field(ge=0.0, le=1.0, allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
Vec3 = tuple[Finite, Finite, Finite]

Mode = Literal["composite", "mip", "minip", "average", "isosurface"]
VolumeModel = Literal["emission_absorption", "emission", "absorption"]
Interpolation = Literal["linear", "nearest"]
ImageFormat = Literal["png", "jpeg", "webp", "npy"]
Quality = Literal["still", "interactive"]


class Model(BaseModel):
    """Frozen, strict about unknown fields, with validated copies."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    def with_(self, **changes: Any):
        """A copy with `changes` applied, validated like a new object (nested models may be dicts)."""
        data = self.model_dump(mode="python")
        data.update(
            {k: (v.model_dump(mode="python") if isinstance(v, BaseModel) else v) for k, v in changes.items()}
        )
        return type(self).model_validate(data)

    def to_json(self) -> dict:
        """The JSON body the service receives: None fields left out (the service's defaults apply)."""
        return self.model_dump(mode="json", exclude_none=True)


class Camera(Model):
    position: Vec3
    target: Vec3
    up: Vec3 = (0.0, 0.0, 1.0)
    projection: Literal["perspective", "orthographic"] = "perspective"
    fov_deg: Annotated[float, Field(gt=0.0, lt=180.0, allow_inf_nan=False)] = 30.0
    ortho_height: Positive | None = None

    @model_validator(mode="after")
    def _check(self):
        pos, tgt, up = (np.asarray(v, dtype=np.float64) for v in (self.position, self.target, self.up))
        fwd = tgt - pos
        if not np.any(fwd != 0.0):
            raise ValueError("camera.position must differ from camera.target")
        fwd = fwd / np.linalg.norm(fwd)
        if not np.any(up != 0.0) or np.linalg.norm(np.cross(fwd, up)) < 1e-6 * np.linalg.norm(up):
            raise ValueError(
                "camera.up must not be parallel to the view direction (target - position) or zero"
            )
        if self.projection == "orthographic" and self.ortho_height is None:
            raise ValueError("camera.ortho_height (> 0, world units) is required for an orthographic camera")
        return self


def _check_sorted(points, name: str) -> None:
    for a, b in zip(points, points[1:]):
        if b[0] < a[0]:
            raise ValueError(f"{name} points must be in non-decreasing value order; {b[0]} follows {a[0]}")


class TransferFunction(Model):
    color: list[tuple[Finite, Unit, Unit, Unit]] = Field(..., min_length=1, max_length=4096)
    opacity: list[tuple[Finite, Unit]] = Field(..., min_length=1, max_length=4096)
    unit_distance: Positive = 1.0

    @model_validator(mode="after")
    def _check(self):
        _check_sorted(self.color, "transfer_function.color")
        _check_sorted(self.opacity, "transfer_function.opacity")
        return self


class Shading(Model):
    ambient: Unit = 0.2
    diffuse: Unit = 0.7
    specular: Unit = 0.2
    shininess: Annotated[float, Field(ge=1.0, le=256.0, allow_inf_nan=False)] = 20.0


class Crop(Model):
    """v2: keep the box [min, max] of continuous index space (0 <= min < max <= n - 1; the upper bound
    needs the volume's dims and is checked by the service)."""

    min: Vec3
    max: Vec3

    @model_validator(mode="after")
    def _check(self):
        if any(lo < 0 for lo in self.min) or any(lo >= hi for lo, hi in zip(self.min, self.max)):
            raise ValueError("crop: need 0 <= min < max on every axis")
        return self


class ClipPlane(Model):
    """v2: keeps the closed half-space (p - point) . normal >= 0."""

    point: Vec3
    normal: Vec3

    @model_validator(mode="after")
    def _check(self):
        if not any(self.normal):
            raise ValueError("clip_planes[].normal must be non-zero")
        return self


class Segment(Model):
    """One label's look: opacity 0 masks its points out of the domain; > 0 replaces the TF's colour and
    alpha there."""

    label: int
    color: tuple[Unit, Unit, Unit] = (1.0, 1.0, 1.0)
    opacity: Unit = 1.0


class Labels(Model):
    """v2: a segmentation volume drawn with the rendered one."""

    volume_id: str
    segments: list[Segment] = Field(..., min_length=1, max_length=256)
    frame: Annotated[int, Field(ge=0)] | None = None

    @model_validator(mode="after")
    def _check(self):
        labels = [s.label for s in self.segments]
        if len(set(labels)) != len(labels):
            raise ValueError("labels.segments must have distinct labels")
        return self


class Light(Model):
    """v2: a directional light travelling along `direction` (world, non-zero)."""

    direction: Vec3
    shadows: bool = False

    @model_validator(mode="after")
    def _check(self):
        if not any(self.direction):
            raise ValueError("light.direction must be non-zero")
        return self


class Scene(Model):
    width: Annotated[int, Field(ge=1, le=4096)] = 512
    height: Annotated[int, Field(ge=1, le=4096)] = 512
    camera: Camera
    transfer_function: TransferFunction
    mode: Mode = "composite"
    volume_model: VolumeModel = "emission_absorption"
    interpolation: Interpolation = "linear"
    sample_distance: Positive | None = None
    shading: Shading | None = None
    iso_value: Finite | None = None
    samples_per_pixel: Annotated[int, Field(ge=1, le=64)] = 1
    background: tuple[Unit, Unit, Unit] = (0.0, 0.0, 0.0)
    format: ImageFormat = "png"
    # service extensions (voxcast's README, "What the contract leaves to the service")
    jpeg_quality: Annotated[int, Field(ge=1, le=100)] = 90
    preintegration: bool | None = None
    jitter: bool | None = None
    quality: Quality = "still"
    resolution_scale: Annotated[float, Field(ge=0.125, le=1.0, allow_inf_nan=False)] | None = None
    # the RMSE the frame's sampling should stay under (the service chooses the step per brick)
    error_target: Annotated[float, Field(ge=1e-4, le=0.5, allow_inf_nan=False)] | None = None
    # a shadowed composite's light transmittance: a shadow ray per sample, or the light-transmittance volume
    shadow_method: Literal["ray", "volume"] = "ray"
    # contract v2
    frame: Annotated[int, Field(ge=0)] | None = None
    crop: Crop | None = None
    clip_planes: list[ClipPlane] | None = Field(None, max_length=6)
    gradient_opacity: list[tuple[Finite, Unit]] | None = Field(None, min_length=1, max_length=4096)
    labels: Labels | None = None
    light: Light | None = None
    estimate_error: bool | None = None

    @model_validator(mode="after")
    def _check(self):
        if self.mode == "isosurface" and self.iso_value is None:
            raise ValueError("iso_value is required when mode is 'isosurface'")
        if self.gradient_opacity is not None:
            _check_sorted(self.gradient_opacity, "gradient_opacity")
        if (
            self.light is not None
            and self.light.shadows
            and self.shading is None
            and self.mode in ("composite", "isosurface")
        ):
            raise ValueError("light.shadows needs shading in composite and isosurface modes")
        return self
