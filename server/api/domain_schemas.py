"""Request shapes of the v2 domain fields (`crop`, `clip_planes`, `labels`), `gradient_opacity` and picking.

Each checks what it can alone (422 naming the field and the allowed range); what needs the volume (crop
bounds against its dims, the label volume's dtype) is checked by server/core/checks.py once the volumes
are known. `to_core()` gives the core types (server/core/scene.py).
"""

from __future__ import annotations

import itertools
from typing import Annotated

from pydantic import BaseModel, Field, model_validator

from server.core import scene as core

Finite = Annotated[float, Field(allow_inf_nan=False)]
Unit = Annotated[float, Field(ge=0.0, le=1.0, allow_inf_nan=False)]
Vec3 = tuple[Finite, Finite, Finite]
NonNegative = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]

MAX_CLIP_PLANES = 6
MAX_SEGMENTS = 256
MAX_PICK_POINTS = 10_000


class Light(BaseModel):
    direction: Vec3 = Field(..., description="world direction the light travels along, non-zero; "
                            "L = -normalize(direction)")
    shadows: bool = Field(False, description="composite and isosurface (needs shading): diffuse and specular "
                          "times the light's transmittance (composite) or visibility (isosurface)")

    @model_validator(mode="after")
    def _check(self):
        if not any(self.direction):
            raise ValueError("light.direction must be non-zero")
        return self

    def to_core(self) -> core.Light:
        return core.Light(tuple(float(c) for c in self.direction), bool(self.shadows))


class Crop(BaseModel):
    min: tuple[NonNegative, NonNegative, NonNegative] = Field(
        ..., description="continuous index [i, j, k] of the kept box's low corner, >= 0")
    max: tuple[NonNegative, NonNegative, NonNegative] = Field(
        ..., description="continuous index of the high corner, > min, <= n - 1 per axis")

    @model_validator(mode="after")
    def _check(self):
        for a, (lo, hi) in enumerate(zip(self.min, self.max)):
            if not lo < hi:
                raise ValueError(f"crop.min[{a}] must be < crop.max[{a}]; got {lo} and {hi}")
        return self

    def to_core(self) -> core.Crop:
        return core.Crop(tuple(self.min), tuple(self.max))


class ClipPlane(BaseModel):
    point: Vec3 = Field(description="a world point [x, y, z] on the plane")
    normal: Vec3 = Field(..., description="non-zero, any length; the kept side is (p - point) . normal >= 0")

    @model_validator(mode="after")
    def _check(self):
        if not any(self.normal):
            raise ValueError("clip_planes[].normal must be non-zero")
        return self

    def to_core(self) -> core.ClipPlane:
        return core.ClipPlane(tuple(self.point), tuple(self.normal))


class Segment(BaseModel):
    label: int = Field(description="the integer label this segment applies to (distinct within the list)")
    color: tuple[Unit, Unit, Unit] = Field((1.0, 1.0, 1.0), description="linear RGB in [0, 1]: replaces the "
                                           "TF colour of the segment's points (composite, isosurface)")
    opacity: Unit = Field(1.0, description="0 masks the segment's points out of the domain")

    def to_core(self) -> core.Segment:
        return core.Segment(self.label, tuple(self.color), float(self.opacity))


class Labels(BaseModel):
    volume_id: str = Field(description="the uploaded label volume (integer dtype), in its own geometry; 404 "
                           "when unknown")
    segments: list[Segment] = Field(..., min_length=1, max_length=MAX_SEGMENTS, description=(
        f"1 to {MAX_SEGMENTS} segments with distinct labels; unlisted labels keep the transfer function"))
    frame: Annotated[int, Field(ge=0)] = Field(0, description="a 4-D label volume's frame (default 0); 422 "
                                               "outside [0, frames - 1]")

    @model_validator(mode="after")
    def _check(self):
        seen = set()
        for s in self.segments:
            if s.label in seen:
                raise ValueError(f"labels.segments: label {s.label} is listed twice; labels must be distinct")
            seen.add(s.label)
        return self

    def to_core(self) -> core.Labels:
        return core.Labels(self.volume_id, tuple(s.to_core() for s in self.segments), self.frame)


ClipPlanes = Annotated[list[ClipPlane], Field(max_length=MAX_CLIP_PLANES)]
GradientOpacity = Annotated[list[tuple[Finite, Unit]], Field(min_length=1, max_length=4096)]


def check_gradient_opacity(points) -> None:
    for a, b in itertools.pairwise(points):
        if b[0] < a[0]:
            raise ValueError(
                f"gradient_opacity points must be in non-decreasing g order; {b[0]} follows {a[0]}")


class PickResult(BaseModel):
    hit: bool = Field(description="whether the ray found a point (composite: 1 - T reaches 0.5; isosurface: "
                      "the hit; mip / minip: the first point where v equals the extreme; average: never)")
    world: Vec3 | None = Field(None, description="the point, world [x, y, z]; null when not hit")
    distance: float | None = Field(None, description="world distance from the ray's origin (off by at most "
                                   "the sample distance); null when not hit")
    value: float | None = Field(None, description="the value there with the scene's interpolation; null when "
                                "not hit")
    label: float | None = Field(None, description="the label volume's raw value there when the scene has "
                                "labels; else null")


class Picks(BaseModel):
    picks: list[PickResult] = Field(description="one per asked image point, in order")
