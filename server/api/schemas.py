"""Request and response shapes of the HTTP API (docs/api.md), as pydantic models.

Field names, meanings and defaults are the contract's; limits outside the contract's ranges are 422 with
the field named. Extensions are marked as such in their descriptions. A validated Scene becomes the core
scene (server/core/scene.py) once, with `to_core()`, in the handler; nothing below the API sees these.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from server.api.domain_schemas import (
    MAX_PICK_POINTS,
    ClipPlanes,
    Crop,
    GradientOpacity,
    Labels,
    Light,
    check_gradient_opacity,
)
from server.core import scene as core
from server.core.camera import basis_of

Finite = Annotated[float, Field(allow_inf_nan=False)]
Unit = Annotated[float, Field(ge=0.0, le=1.0, allow_inf_nan=False)]
Vec3 = tuple[Finite, Finite, Finite]


class ErrorBody(BaseModel):
    """Every error answer's body."""

    detail: str = Field(description="what was wrong, naming the field and the allowed range, so that a "
                        "person can act on it")


ERROR_MEANINGS = {
    400: "the file is damaged, truncated or not the format its name says (or the multipart body is "
    "malformed)",
    401: "the service has a token (VOXCAST_TOKEN) and the request lacks `Authorization: Bearer <token>`",
    404: "no volume with that id (GET /volumes lists them)",
    413: "over a size limit: the request body (VOXCAST_MAX_UPLOAD_BYTES), the stored volume "
    "(VOXCAST_MAX_VOLUME_BYTES) or the GPU budget; the message names the limit",
    415: "the file's extension names no supported format (and its content is not DICOM), or a DICOM "
    "transfer syntax no installed decoder reads",
    422: "a field is missing or out of range; the message names the field and the allowed range",
    503: "the renderer is busy (the render queue is full; Retry-After says when to try again) or "
    "unavailable, or the volume store (an object store shared by replicas) cannot be reached",
    507: "the server's disk is full; nothing was stored",
}


def error_responses(*codes: int) -> dict[int, dict]:
    """OpenAPI `responses` for the error statuses an operation can return, each with the real body."""
    return {code: {"model": ErrorBody, "description": ERROR_MEANINGS[code]} for code in codes}


class SegmentInfo(BaseModel):
    """One segment of a label volume."""

    label: int = Field(description="the integer label value of the segment's samples")
    name: str | None = Field(None, description="the name the file gives it (.seg.nrrd), else null")
    color: tuple[float, float, float] | None = Field(None, description="the colour the file gives it (linear "
                                                     "RGB in [0, 1]), else null")


FrameField = Annotated[int, Field(ge=0, description="which frame of a 4-D volume (0 for 3-D volumes); 422 "
                                  "outside [0, frames - 1]")]


class VolumeInfo(BaseModel):
    id: str = Field(description="the volume's id: 16 hex digits made by the server")
    name: str = Field(description="the upload's `name` field, else a name from the file (DICOM series "
                      "description) or the file name")
    dims: list[int] = Field(description="[nx, ny, nz]: samples along the i, j and k index axes (each >= 2)")
    dtype: str = Field(description="the stored sample type: uint8, int8, uint16, int16 or float32")
    spacing: list[float] = Field(description="[dx, dy, dz]: world distance (mm) between samples along i, "
                                 "j, k")
    origin: list[float] = Field(description="[x, y, z]: the world (RAS) position of sample (0, 0, 0)")
    direction: list[list[float]] = Field(description="3 rows of D: direction[r][c] is world component r of "
                                         "index axis c (the columns are the world directions of i, j, k)")
    range: list[float] = Field(description="[min, max] of the stored values, over every frame")
    bytes: int = Field(description="stored size: nx * ny * nz * itemsize * frames")
    frames: int = Field(1, description="frames of a 4-D volume (1 for a 3-D volume); `frame` picks one")
    frame_interval_s: float | None = Field(None, description="seconds between frames, null when the file "
                                           "does not say (and for 3-D volumes)")
    gpu_resident: bool = Field(False, description="extension: whether a texture of the volume is on the GPU "
                               "now; when false, the next render first uploads it (seconds for a large "
                               "volume), so a client may say so while it waits")
    gpu_frames: list[int] = Field([], description="extension: the frames whose textures are on the GPU now "
                                  "(a frame not listed is uploaded by the render that asks for it)")
    is_labels: bool = Field(False, description="a label volume (segmentation): integer labels per sample")
    segments: list[SegmentInfo] | None = Field(
        None, description="a label volume's segments: those its file names (.seg.nrrd), else one per "
        "distinct non-zero label (no name or colour); null for other volumes")


class Histogram(BaseModel):
    edges: list[float] = Field(description="bins + 1 increasing edges over the volume's value range (every "
                               "frame's); a constant volume v gets [v, v + 1]")
    counts: list[int] = Field(description="samples of the asked frame per bin (numpy.histogram: the last bin "
                              "is closed)")


class ProbeRequest(BaseModel):
    points: list[Vec3] = Field(..., max_length=1_000_000, description="world points [x, y, z] (mm, RAS), "
                               "up to 1,000,000")
    interpolation: Literal["linear", "nearest"] = Field("linear", description="trilinear, or the nearest "
                                                        "sample (index floor(x + 0.5) per axis)")
    frame: FrameField = 0


class ProbeResult(BaseModel):
    values: list[float | None] = Field(description="one per point: the reconstructed value, or null outside "
                                       "the volume's domain")


class Camera(BaseModel):
    """The camera: forward = normalize(target - position), right = normalize(forward x up), true_up = right x
    forward; pixels are square, row 0 at the top."""

    position: Vec3 = Field(description="the eye, world [x, y, z]; rays start here (no near clipping)")
    target: Vec3 = Field(description="the point looked at, world [x, y, z]; must differ from position")
    up: Vec3 = Field((0.0, 0.0, 1.0), description="the image's up direction, world; not parallel to "
                     "target - position")
    projection: Literal["perspective", "orthographic"] = Field("perspective", description="perspective rays "
                                                               "from the eye, or parallel rays along forward")
    fov_deg: Annotated[float, Field(gt=0.0, lt=180.0, allow_inf_nan=False)] = Field(
        30.0, description="perspective: the vertical field of view in degrees, in (0, 180)")
    ortho_height: Annotated[float, Field(gt=0.0, allow_inf_nan=False)] | None = Field(
        None, description="orthographic (required there): the image's height in world units, > 0")

    @model_validator(mode="after")
    def _check(self):
        basis_of(self.to_core())  # ValueError naming the field; kept for the plan of this camera
        return self

    def to_core(self) -> core.Camera:
        return core.Camera(tuple(self.position), tuple(self.target), tuple(self.up), self.projection,
                           float(self.fov_deg), self.ortho_height)


def _check_sorted(points, name: str) -> None:
    for a, b in zip(points, points[1:]):
        if b[0] < a[0]:
            raise ValueError(
                f"transfer_function.{name} points must be in non-decreasing value order; {b[0]} follows "
                f"{a[0]}"
            )


class TransferFunction(BaseModel):
    """Piecewise-linear colour and opacity over data values (constant beyond the end points; at a repeated
    value a step, taking the last point's value there)."""

    color: list[tuple[Finite, Unit, Unit, Unit]] = Field(..., min_length=1, max_length=4096, description=(
        "1 to 4096 points [value, r, g, b] in non-decreasing value order; colours linear RGB in [0, 1]"))
    opacity: list[tuple[Finite, Unit]] = Field(..., min_length=1, max_length=4096, description=(
        "1 to 4096 points [value, alpha] in non-decreasing value order; alpha in [0, 1] is the opacity of a "
        "path of length unit_distance through material of that value"))
    unit_distance: Annotated[float, Field(gt=0.0, allow_inf_nan=False)] = Field(
        1.0, description="world length the alphas refer to, > 0: extinction = -ln(1 - alpha) / unit_distance")

    @model_validator(mode="after")
    def _check(self):
        _check_sorted(self.color, "color")
        _check_sorted(self.opacity, "opacity")
        return self

    def to_core(self) -> core.TransferFunction:
        return core.TransferFunction(tuple(tuple(p) for p in self.color),
                                     tuple(tuple(p) for p in self.opacity),
                                     float(self.unit_distance))


class Shading(BaseModel):
    """Phong shading with a headlight (or `light`): min(c (ambient + diffuse |N.L|) +
    specular |N.H|^shininess, 1) per channel; N = -grad v / |grad v| of the trilinear reconstruction."""

    ambient: Unit = Field(0.2, description="in [0, 1]")
    diffuse: Unit = Field(0.7, description="in [0, 1]")
    specular: Unit = Field(0.2, description="in [0, 1] (white specular)")
    shininess: Annotated[float, Field(ge=1.0, le=256.0, allow_inf_nan=False)] = Field(
        20.0, description="the specular exponent, in [1, 256]")

    def to_core(self) -> core.Shading:
        return core.Shading(self.ambient, self.diffuse, self.specular, self.shininess)


Mode, VolumeModel, Interpolation = core.Mode, core.VolumeModel, core.Interpolation
ImageFormat = Literal["png", "jpeg", "webp", "npy"]


class Scene(BaseModel):
    """A render request: one frame of a volume (POST /volumes/{id}/render). Fields left out take the
    defaults; extensions are marked as such."""

    model_config = ConfigDict(extra="ignore")

    width: Annotated[int, Field(ge=1, le=4096)] = Field(
        512, description="image width in pixels, in [1, 4096] (and width * height <= "
        "VOXCAST_MAX_IMAGE_PIXELS)")
    height: Annotated[int, Field(ge=1, le=4096)] = Field(
        512, description="image height in pixels, in [1, 4096]")
    camera: Camera = Field(description="required: where the rays come from")
    transfer_function: TransferFunction = Field(description="required: colour and opacity of data values")
    mode: Mode = Field("composite", description="composite (emission-absorption integral), mip / minip "
                       "(max / min along the ray), average (length-weighted mean) or isosurface (first point "
                       "with v >= iso_value)")
    volume_model: VolumeModel = Field("emission_absorption", description="composite only: "
                                      "emission_absorption, emission (pixel = min(background + integral c "
                                      "sigma, 1)) or absorption (pixel = T_end * background)")
    interpolation: Interpolation = Field("linear", description="reconstruction between samples: trilinear, "
                                         "or the nearest sample")
    sample_distance: Annotated[float, Field(gt=0.0, allow_inf_nan=False)] | None = Field(
        None, description="world distance between samples along a ray, > 0; null = the service's default "
        "(min(spacing) / 2); never changed by the service (422 when a ray would need too many)")
    shading: Shading | None = Field(None, description="null (unshaded) or Phong shading of composite samples "
                                    "and isosurface hits")
    iso_value: Finite | None = Field(None, description="isosurface mode (required there): the data value of "
                                     "the surface")
    samples_per_pixel: Annotated[int, Field(ge=1, le=64)] = Field(
        1, description="rays per pixel in [1, 64], in a deterministic pattern inside the pixel; the pixel is "
        "their mean")
    background: tuple[Unit, Unit, Unit] = Field((0.0, 0.0, 0.0), description="linear RGB in [0, 1] behind "
                                                "the volume")
    format: ImageFormat = Field("png", description="png (8-bit RGB), jpeg, webp, or npy: float32 (height, "
                                "width, 4) linear RGB + alpha")
    jpeg_quality: Annotated[int, Field(ge=1, le=100, description="extension: jpeg/webp encoder quality")] = 90
    preintegration: bool | None = Field(
        default=None,
        description="extension: composite (emission_absorption, absorption) integrates each segment with a "
        "pre-integrated TF table (true) or the trapezoidal rule on point samples (false); null = the "
        "service's default (docs/accuracy.md)",
    )
    jitter: bool | None = Field(
        default=None,
        description="extension: composite offsets each ray's first sample by a deterministic per-pixel "
        "fraction of a step (no wood-grain rings; same request, same bytes); null = the service's "
        "default (docs/accuracy.md)",
    )

    frame: FrameField = 0

    quality: Literal["still", "interactive"] = Field(
        default="still",
        description="extension: 'still' is the exact frame; 'interactive' renders at half the resolution "
        "per axis (upscaled on the server) with twice the default sample distance: several times faster, "
        "for frames during interaction (docs/performance.md)",
    )
    resolution_scale: Annotated[float, Field(ge=0.125, le=1.0, allow_inf_nan=False)] | None = Field(
        default=None,
        description="extension: ray-cast ceil(width * s) x ceil(height * s) pixels and upscale them "
        "bilinearly on the server to width x height (VTK's ImageSampleDistance is 1 / s); null = 1 for "
        "'still', 0.5 for 'interactive' (docs/performance.md)",
    )

    crop: Crop | None = Field(default=None, description="v2: keep the index-space box [min, max]")
    clip_planes: ClipPlanes = Field(default_factory=list, description="v2: up to 6 half-spaces kept")
    gradient_opacity: GradientOpacity | None = Field(
        default=None, description="v2: [g, factor] points; composite opacity alpha(v) G(|grad v|)")
    labels: Labels | None = Field(default=None, description="v2: a label volume drawn with the volume")
    light: Light | None = Field(default=None, description="v2: null (the headlight) or a directional light "
                                "{direction, shadows}")
    estimate_error: bool = Field(
        default=False,
        description="v2: the response carries X-Error-Estimate: rmse=...; max=..., this frame's estimated "
        "error against the exact frame (a second frame at a finer step, half of it or an eighth for "
        "isosurfaces, the difference scaled by the mode's measured error model; the image is unchanged; "
        "docs/api.md, docs/accuracy.md)")
    error_target: Annotated[float, Field(ge=core.ERROR_TARGET_MIN, le=core.ERROR_TARGET_MAX,
                                         allow_inf_nan=False)] | None = Field(
        default=None,
        description=f"extension: an RMSE (over R, G, B and A in [0, 1], against the converged frame) in "
        f"[{core.ERROR_TARGET_MIN:g}, {core.ERROR_TARGET_MAX:g}] that the frame's sampling should stay "
        "under: with sample_distance null, composite, mip and minip march each brick with the largest step "
        "whose modelled error fits (X-Sample-Distance: the smallest step, X-Sample-Distance-Max: the "
        "largest; docs/accuracy.md); ignored when sample_distance is given; null = the fixed default step")
    shadow_method: Literal["ray", "volume"] = Field(
        default="ray",
        description="extension: how a shadowed composite (light.shadows) gets the light's transmittance: "
        "'ray' marches a shadow ray from every shaded sample (the default: within the accuracy targets); "
        "'volume' reads a light-transmittance volume computed once per volume, TF, light and domain and "
        "reused across camera moves (faster, larger error: docs/accuracy.md, 'Shadows'); needs a GL 4.3 "
        "host, else 'ray' is used (X-Render-Variant ends /light-volume when it ran)")

    @model_validator(mode="after")
    def _check(self):
        if self.mode == "isosurface" and self.iso_value is None:
            raise ValueError("iso_value is required when mode is 'isosurface'")
        if self.gradient_opacity is not None:
            check_gradient_opacity(self.gradient_opacity)
        if (self.light is not None and self.light.shadows and self.shading is None
                and self.mode in ("composite", "isosurface")):
            raise ValueError("light.shadows needs shading in composite and isosurface modes; shading is null")
        return self

    def to_core(self) -> core.Scene:
        """The scene as the layers below the API take it (server/core/scene.py); format and jpeg_quality
        stay here: encoding is the API's."""
        return core.Scene(
            camera=self.camera.to_core(),
            transfer_function=self.transfer_function.to_core(),
            width=self.width,
            height=self.height,
            mode=self.mode,
            volume_model=self.volume_model,
            interpolation=self.interpolation,
            sample_distance=self.sample_distance,
            shading=self.shading.to_core() if self.shading is not None else None,
            iso_value=self.iso_value,
            samples_per_pixel=self.samples_per_pixel,
            background=tuple(self.background),
            preintegration=self.preintegration,
            jitter=self.jitter,
            quality=self.quality,
            resolution_scale=self.resolution_scale,
            frame=self.frame,
            crop=self.crop.to_core() if self.crop is not None else None,
            clip_planes=tuple(p.to_core() for p in self.clip_planes),
            gradient_opacity=(tuple(tuple(p) for p in self.gradient_opacity)
                              if self.gradient_opacity is not None else None),
            labels=self.labels.to_core() if self.labels is not None else None,
            light=self.light.to_core() if self.light is not None else None,
            estimate_error=self.estimate_error,
            error_target=self.error_target,
            shadow_method=self.shadow_method,
        )


class PickRequest(BaseModel):
    scene: Scene = Field(description="the scene whose rays are picked (its camera, TF, mode, domain, frame)")
    pixels: list[tuple[Finite, Finite]] = Field(
        ..., min_length=1, max_length=MAX_PICK_POINTS,
        description="image points [col, row] in pixel units; [0.5, 0.5] is the top-left pixel's centre")
