"""A scene and a volume turned into a plan: what to draw, in physical terms, GL-free.

The plan says which domain (the volume's box and value range), which camera frame, which step and
integrator, which transfer-function tables, which shading and which frame size; it knows nothing of
programs, uniforms or texture units: server/render/binding.py turns a plan and the GPU resources into
those, in one place. Pure numpy, so it is built off the GL thread. Also the ONE place of the service's
defaults (sample distance, pre-integration, jitter, interactive quality) and of the limits a scene is
checked against (InvalidRequest, answered 422, naming the field and the limit).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import threading
from dataclasses import dataclass
from typing import Literal

import numpy as np
from cachetools import LRUCache

from server.config import Settings
from server.core import adaptive
from server.core.camera import CameraBasis, basis_of, pixel_rect, subpixel_offsets
from server.core.preintegration import Pieces, tf_is_sharp, tf_pieces
from server.core.scene import Interpolation, Mode, Scene, Shading, VolumeModel
from server.core.transfer import TransferTable, build_table, evaluate
from server.errors import InvalidRequest
from server.volumes.model import Volume

# Default sample distance (scene.sample_distance = null): the smallest spacing / this, i.e. two samples
# per voxel along the finest axis (Nyquist for the trilinear reconstruction along that axis), made
# coarser only when a ray could otherwise exceed max_samples_per_ray (the header says what was used).
# Tune it here from the speed-vs-error benchmark.
DEFAULT_SAMPLES_PER_VOXEL = 2.0

# Shadows (issue 19). A shaded composite's error is first order in the sample distance (the contract's
# normal jumps at every cell face), and at two samples per voxel its largest pixel error, 1.8e-2 - 3.4e-2
# with shadows on the hard cases of tests/gl/test_shadows.py, misses the targets (RMSE <= 4e-3, max <=
# 2e-2); at four it is 0.9e-2 - 1.5e-2 (docs/accuracy.md, bench/shadow_step.py). So a shadowed composite's
# DEFAULT sample distance is the smallest spacing / SHADOW_SAMPLES_PER_VOXEL (the per-frame limit may
# coarsen it back to the plain default; an explicit sample_distance is always honoured). The shadow rays
# march at the plain default step, or at the primary's where that is coarser: the shadow term is smooth
# (second order) and halving its step from there changed no error by more than 1e-4 (ibid.). A light
# without shadows, and the isosurface (its hit is refined), keep the plain default.
SHADOW_SAMPLES_PER_VOXEL = 4.0

# llvmpipe (the CPU rasteriser these frames are measured on) ends every loop of a fragment once all of
# them together have run LOOP_ITERATIONS (Mesa's LP_MAX_TGSI_LOOP_ITERATIONS), silently: shadow rays from
# every shaded sample of a long primary ray used it up and the primary ray stopped early (a wrong alpha,
# up to 0.5 on the MRI). A shadow ray therefore takes at most shadow_sample_cap() samples (it marches at
# the coarser step that fits, common/shadow.glsl), sized so that the primary march's worst case stays
# within LOOP_SHARE of the budget. Per shadow ray: one iteration per SHADOW_UNROLL samples, one per chunk
# and one per brick crossed (SHADOW_ITERATIONS_PER_SAMPLE, conservatively); per primary sample about
# PRIMARY_ITERATIONS_PER_SAMPLE. The same cap on every device, so a scene gives the same frame everywhere.
LOOP_ITERATIONS = 65535
LOOP_SHARE = 0.9
SHADOW_ITERATIONS_PER_SAMPLE = 0.5  # 1/4 (unrolled by 4) + 1/16 (chunks) + ~1/8 (bricks of 8 at 1/2 voxel)
PRIMARY_ITERATIONS_PER_SAMPLE = 1.25

# The light-transmittance volume (`shadow_method: "volume"`, a Scene extension; shaders/lightvol.comp):
# T_L at the nodes of a grid LIGHT_VOLUME_FACTOR times as fine as the volume's per axis, each by a full
# shadow march (no per-frame sample cap: one ray per texel), read trilinearly by the shaded samples. At
# the volume's own resolution the interpolation alone errs by up to 3.9e-2 on the CT phantom; twice as
# fine per axis divides it by ~4 (bench/light_volume.py, docs/accuracy.md). Finer grids cost 8x per
# halving; over LIGHT_VOLUME_MAX_TEXELS (64 MB as R32F) the factor drops to 1, and a volume over that at
# factor 1 falls back to shadow rays.
LIGHT_VOLUME_FACTOR = 2
LIGHT_VOLUME_MAX_TEXELS = 16 * 1024 * 1024

# The gradient counts as vanishing (shading falls back to min(c (ambient + diffuse), 1)) when
# |grad v| (world) <= GRADIENT_EPSILON_REL * max|v| / max(spacing): a change of one millionth of the
# data's magnitude per voxel. The gradient comes from exactly fetched samples, so a constant region has
# exactly 0; the threshold sits ~10x above float32 rounding of differences of values near max|v|.
GRADIENT_EPSILON_REL = 1e-6

# `quality: "interactive"` (a Scene extension; "still", the default, is the exact frame): the frame is
# rendered at INTERACTIVE_SCALE of the resolution per axis and upscaled bilinearly on the GPU, and the
# default sample distance is INTERACTIVE_STEP times coarser. `resolution_scale` (another extension) sets
# the fraction for either quality (0.125 to 1, the schema's bounds). Shading keeps the
# exact gradient: precomputed gradients were measured NOT to lower the error at equal time on the real MRI
# (docs/performance.md), and removed.
INTERACTIVE_SCALE = 0.5
INTERACTIVE_STEP = 2.0

# Composite (emission_absorption, absorption) with `"preintegration": null` integrates segments exactly
# over the TF's pieces when the TF is sharp (a step or an opacity piece narrower than a tenth of the data
# range: server/core/preintegration.py, tf_is_sharp), else with the point-sampled trapezoid: the choice
# that gave the lower error at equal time in the benchmark (docs/accuracy.md; on a smooth TF the
# pre-integrated chord error does not cancel along the ray, "Pre-integration on a smooth TF"). True /
# False here would force one for every null scene.
DEFAULT_PREINTEGRATION: bool | None = None

# Early ray termination (composite): the march stops once the transmittance is below this. What it drops
# is at most EARLY_TERMINATION * max(colour, background) per channel (docs/accuracy.md). The error
# estimate's companion frame runs with 0 (never), as the exact frame has no termination.
EARLY_TERMINATION = 1e-4
# An interactive frame (quality "interactive": what the page sends while a user drags) stops at T < 1e-3:
# it drops at most 1e-3 per channel (a quarter of an 8-bit step), beside the RMSE of 4e-3 to 2e-2 its
# half resolution and double step already have on the bench scenes, which it moved by at most 0.3 %, for
# 0-11 % less CPU a frame. A frame whose steps error_target chooses stops once what is left is at most
# TERMINATION_SHARE of the target, between EARLY_TERMINATION and INTERACTIVE_TERMINATION (its RMSE moved
# by at most 1 %, 0-15 % less CPU). docs/performance.md, "Early termination of interactive frames, and
# of error_target's".
INTERACTIVE_TERMINATION = 1e-3
TERMINATION_SHARE = 0.1

# Composite offsets each ray's sample grid by a deterministic per-pixel fraction of a step (common/march.glsl,
# ray_jitter) unless the scene says `"jitter": false`: no wood-grain rings (docs/accuracy.md).
DEFAULT_JITTER = True

# `error_target` (a Scene extension): the per-brick adaptive step (server/core/adaptive.py) applies to these
# modes when the client leaves the sample distance to the service; the budget's calibration constants
# (ATTENUATION: what the model's strict per-ray error over-estimates the measured frame RMSE by, with a
# factor of 2 to spare; docs/accuracy.md, "Adaptive sampling") per kind of error.
ADAPTIVE_MODES = ("composite", "mip", "minip")
# error_target with fewer rays than pixels: the output-size pass marches a pixel when a channel of its four
# coarse texels spreads by more than REFINE_THRESHOLD * error_target, and interpolates them otherwise
# (measured, docs/performance.md, "Adaptive sampling")
REFINE_THRESHOLD = 1.0
ADAPTIVE_STATS_KEPT = 8  # volumes whose brick statistics are kept (a second each for 256^3)


def default_sample_distance(volume: Volume, max_samples_per_ray: int | None = None,
                            samples_per_voxel: float = DEFAULT_SAMPLES_PER_VOXEL) -> float:
    """min(spacing) / samples_per_voxel, coarsened only as far as the per-ray limit needs."""
    d = min(volume.geometry.spacing) / samples_per_voxel
    if max_samples_per_ray is not None:
        d = max(d, domain_diagonal(volume) / (max_samples_per_ray - 1) * (1 + 1e-12))
    return d


def domain_diagonal(volume: Volume) -> float:
    """World length of the domain's diagonal: no ray inside the domain is longer."""
    dims = tuple(int(n) for n in volume.dims)
    try:
        return _diagonal(dims, volume.geometry)
    except TypeError:  # a geometry built by hand with lists (unhashable): no cache
        return _diagonal.__wrapped__(dims, volume.geometry)


# A plan asks for the diagonal three times (default step, limits, the march's worst case), and numpy's
# small-array calls cost tens of microseconds each: once per (dims, geometry), a frozen, hashable pair.
@functools.lru_cache(maxsize=64)
def _diagonal(dims: tuple[int, int, int], geometry) -> float:
    m = geometry.index_to_world_matrix()[:3, :3]
    return float(np.linalg.norm(m @ (np.asarray(dims, dtype=np.float64) - 1.0)))


@dataclass(frozen=True)
class Domain:
    """The volume's box and values: samples on the vertices of the closed index box [0, n-1]."""

    dims: tuple[int, int, int]  # (nx, ny, nz) samples
    index_to_world: np.ndarray  # 4x4, float64
    spacing: tuple[float, float, float]
    value_range: tuple[float, float]  # (min, max) of the stored values
    dtype: str  # the stored dtype's name (uint8, int16, float32, ...)


@dataclass(frozen=True)
class Clip:
    """The v2 clip region in the volume's INDEX space: the crop box clamped into [0, n-1], and each clip
    plane as (m, c) with |m| = 1, kept where m . x + c >= 0 (the world half-space (p - q) . n >= 0 with
    p = M x + o: m ~ M^T n, c ~ (o - q) . n)."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    planes: tuple[tuple[float, float, float, float], ...]


def clip_of(scene: Scene, volume: Volume) -> Clip | None:
    """The scene's crop and clip planes for this volume, or None when it has neither."""
    if scene.crop is None and not scene.clip_planes:
        return None
    top = np.asarray(volume.dims, dtype=np.float64) - 1.0
    lo, hi = np.zeros(3), top
    if scene.crop is not None:
        lo = np.clip(np.asarray(scene.crop.min, dtype=np.float64), 0.0, top)
        hi = np.clip(np.asarray(scene.crop.max, dtype=np.float64), 0.0, top)
    m4 = volume.geometry.index_to_world_matrix()
    planes = []
    for p in scene.clip_planes:
        n = np.asarray(p.normal, dtype=np.float64)
        m = m4[:3, :3].T @ n
        scale = float(np.linalg.norm(m))
        c = float((m4[:3, 3] - np.asarray(p.point, dtype=np.float64)) @ n)
        planes.append((*(float(v) for v in m / scale), c / scale))
    return Clip(tuple(float(v) for v in lo), tuple(float(v) for v in hi), tuple(planes))


@dataclass(frozen=True, eq=False)
class LabelPlan:
    """A segmentation drawn with the volume: the label volume (the frame the scene names), the listed
    labels in the scene's order, each segment's look (rgb, opacity) and the affine map from the rendered
    volume's index space to the label volume's (nearest sample there, label 0 outside its box)."""

    volume: Volume
    labels: tuple[float, ...]
    looks: np.ndarray  # (S, 4) float32: colour and opacity of segment s (a row per listed label)
    to_label: np.ndarray  # 4x4 float64: rendered index -> label index
    outside: int  # the segment of label 0 (applies outside the label box), -1 when 0 is not listed


def labels_of(scene: Scene, volume: Volume, label_volume: Volume | None) -> LabelPlan | None:
    if scene.labels is None:
        return None
    if label_volume is None:
        raise ValueError("scene.labels names a label volume: build_plan needs it (label_volume=)")
    segs = scene.labels.segments
    labels = tuple(float(s.label) for s in segs)
    looks = np.array([[*s.color, s.opacity] for s in segs], dtype=np.float32)
    m = volume.geometry.index_to_world_matrix()
    to_label = np.linalg.inv(label_volume.geometry.index_to_world_matrix()) @ m
    outside = labels.index(0.0) if 0.0 in labels else -1
    return LabelPlan(label_volume, labels, looks, to_label, outside)


@dataclass(frozen=True)
class LightVolumePlan:
    """The light-transmittance volume a shadowed composite reads (shadow_method "volume"): its cache key
    (everything its extinction depends on, nothing of the camera), texels per axis (x, y, z) and the
    factor (texel k is the index point k / factor)."""

    key: str
    size: tuple[int, int, int]
    factor: float
    max_samples: int  # a texel's shadow march: the whole loop budget (one ray per invocation)
    volume_id: str = ""  # the volume it is built from (its deletion releases it)

    @property
    def texels(self) -> int:
        return self.size[0] * self.size[1] * self.size[2]


def light_volume_of(scene: Scene, volume: Volume, plan: RenderPlan) -> LightVolumePlan | None:
    """The light volume of a shadowed composite asking for one (None: shadow rays)."""
    if scene.shadow_method != "volume" or not shadowed_composite(scene) or plan.shadow_step is None:
        return None
    dims = tuple(int(n) for n in volume.dims)
    for factor in (LIGHT_VOLUME_FACTOR, 1):
        size = tuple((n - 1) * factor + 1 for n in dims)
        if size[0] * size[1] * size[2] <= LIGHT_VOLUME_MAX_TEXELS:
            break
    else:
        return None
    labels = plan.labels
    what = (volume.id, volume.frame, plan.tf_key, plan.volume_model, plan.interpolation, plan.light[0],
            plan.clip, plan.gradient_opacity_key, plan.shadow_step, factor, None if labels is None else (
                labels.volume.id, labels.volume.frame, labels.labels, labels.looks.tobytes(), labels.outside))
    key = "lightvol:" + hashlib.sha256(repr(what).encode()).hexdigest()[:24]
    return LightVolumePlan(key, size, float(factor), shadow_sample_cap(1, 1, 1), volume.id)


def check_light_volume(volume: Volume, settings: Settings, lv: LightVolumePlan, shadow_step: float) -> None:
    """The light volume's build counts as its texels x the samples of a texel's shadow march."""
    per = min(math.ceil(domain_diagonal(volume) / shadow_step) + 1, lv.max_samples)
    n = lv.texels * per
    if n > settings.max_shadow_samples_per_frame:
        raise InvalidRequest(
            f"shadow_method 'volume' marches texels * samples per shadow ray = {lv.texels} * {per} = {n:.4g} "
            f"shadow samples, over this service's limit of {settings.max_shadow_samples_per_frame:.4g} "
            "(max_shadow_samples_per_frame); use shadow_method 'ray' or set light.shadows to false"
        )


@dataclass(frozen=True, eq=False)
class RenderPlan:
    """One frame, decided: everything below is in world units, data values and pixels."""

    volume_id: str
    domain: Domain
    mode: Mode
    volume_model: VolumeModel  # composite's optical model
    interpolation: Interpolation
    integrator: Literal["trapezoid", "preintegrated"]  # how composite integrates a segment
    shading: Shading | None  # None where it does not apply (MIP, average, composite's absorption model)
    camera: CameraBasis  # world frame of the contract's camera; the headlight is -camera.forward
    width: int  # rays cast per row / column (the scene's size times its resolution scale)
    height: int
    output_size: tuple[int, int] | None  # (width, height) to upscale to, when fewer rays are cast
    sample_distance: float  # world
    max_steps: int  # segments per ray at most (the service's limit)
    max_samples_per_ray: int  # what this scene's longest ray needs
    subpixel_offsets: np.ndarray  # (samples_per_pixel, 2) ray offsets inside a pixel
    background: tuple[float, float, float]
    jitter: bool  # composite: a per-pixel fraction of a step before the first sample
    unit_distance: float  # the TF's, world
    iso_value: float
    iso_color: tuple[float, float, float]  # c(iso_value), exact
    gradient_epsilon: float  # |grad v| (data units per world unit) at or below which it vanishes
    tf_key: str  # names the TF over this data range (texture and occupancy caches)
    tf_table: TransferTable
    tf_opacity: tuple[tuple[float, float], ...]  # the exact TF's opacity points (brick occupancy)
    preint_key: str | None = None  # the TF's pieces, when integrator == "preintegrated" (exact segments)
    preint_pieces: Pieces | None = None
    skip_empty_space: bool = True  # bricks; False only for tests that compare with the full march
    termination: float = EARLY_TERMINATION  # composite: stop once T is below it (0: never)
    clip: Clip | None = None  # v2 crop and clip planes (None: the volume's whole box)
    gradient_opacity: TransferTable | None = None  # composite: G(|grad v|) in .a (None: off)
    gradient_opacity_key: str | None = None
    labels: LabelPlan | None = None  # v2 segmentation (None: off)
    shadow_step: float | None = None  # world step of the shadow rays (None: no shadows)
    shadow_max_samples: int = 1 << 20  # samples a shadow ray may take at most (shadow_sample_cap)
    light: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None  # v2 (L, H), world
    # unit vectors of a directional light; None: the headlight L = V = H = -camera.forward (and for
    # scenes without shading, where no light is seen)
    step_levels: np.ndarray | None = None  # error_target: uint8 (bz, by, bx), brick b marched with the
    # step sample_distance * 2^level (server/core/adaptive.py); None: sample_distance everywhere
    step_key: str | None = None  # names step_levels (the texture cache)
    refine_threshold: float | None = None  # error_target with fewer rays than pixels: the output-size
    # pass marches the pixels whose coarse neighbours differ by more than this (raycast.frag, REFINE)
    light_volume: LightVolumePlan | None = None  # shadow_method "volume": T_L from it, not shadow rays

    @property
    def sample_distance_max(self) -> float:
        """The largest step the frame uses (X-Sample-Distance-Max)."""
        if self.step_levels is None:
            return self.sample_distance
        return self.sample_distance * 2.0 ** int(self.step_levels.max())

    @property
    def samples_per_pixel(self) -> int:
        return len(self.subpixel_offsets)


def check_limits(scene: Scene, volume: Volume, settings: Settings, d: float, given: bool,
                 shadow_step: float | None = None) -> int:
    """Refuse (InvalidRequest = 422) a scene over the service's limits; returns samples per ray (max).
    shadow_step (world; None: no shadow rays): the shadow rays' samples, most of a shadowed frame's work,
    are counted too (shadow_samples_of), against max_shadow_samples_per_frame."""
    pixels = scene.width * scene.height
    if pixels > settings.max_image_pixels:
        raise InvalidRequest(
            f"width * height = {scene.width} * {scene.height} = {pixels} pixels is over this service's limit "
            f"of {settings.max_image_pixels} pixels (max_image_pixels)"
        )
    diag = domain_diagonal(volume)
    per_ray = math.ceil(diag / d) + 1
    if per_ray > settings.max_samples_per_ray:
        what = f"sample_distance = {d:g}" if given else f"the default sample_distance {d:g}"
        raise InvalidRequest(
            f"{what} needs up to {per_ray} samples per ray through this volume (its diagonal is {diag:g} "
            f"world units), over the limit of {settings.max_samples_per_ray} (max_samples_per_ray); use "
            f"sample_distance >= {diag / (settings.max_samples_per_ray - 1):.6g}"
        )
    covered = covered_pixels(scene, volume)
    per_frame = covered * scene.samples_per_pixel * per_ray
    if per_frame > settings.max_samples_per_frame:
        raise InvalidRequest(
            f"pixels covered by the volume * samples_per_pixel * samples per ray = {covered} (of width * "
            f"height = {pixels}) * {scene.samples_per_pixel} * {per_ray} = {per_frame:.4g} samples, over "
            "this service's limit of "
            f"{settings.max_samples_per_frame:.4g} per frame (max_samples_per_frame); lower the image size "
            "or samples_per_pixel, or raise sample_distance"
        )
    if shadow_step is not None:
        rays, per_shadow = shadow_samples_of(scene, volume, per_ray, shadow_step)
        shadow_frame = covered * scene.samples_per_pixel * rays * per_shadow
        if shadow_frame > settings.max_shadow_samples_per_frame:
            raise InvalidRequest(
                "light.shadows casts pixels covered by the volume * samples_per_pixel * shadow rays per ray "
                f"* samples per shadow ray = {covered} (of width * height = {pixels}) * "
                f"{scene.samples_per_pixel} * {rays} * {per_shadow} = {shadow_frame:.4g} shadow samples, "
                f"over this service's limit of {settings.max_shadow_samples_per_frame:.4g} per frame "
                "(max_shadow_samples_per_frame); lower the image size or samples_per_pixel, raise "
                "sample_distance, or set light.shadows to false"
            )
    return per_ray


def shadow_samples_of(scene: Scene, volume: Volume, per_ray: int, shadow_step: float) -> tuple[int, int]:
    """(shadow rays per primary ray, the most samples one of them takes): a composite casts one from every
    shaded sample, an isosurface one from its hit; a shadow ray marches the domain's diagonal at most, at
    shadow_step, and never more than shadow_sample_cap samples (common/shadow.glsl)."""
    rays = per_ray if scene.mode == "composite" else 1
    cap = shadow_sample_cap(per_ray, scene.samples_per_pixel, rays)
    return rays, min(math.ceil(domain_diagonal(volume) / shadow_step) + 1, cap)


def covered_pixels(scene: Scene, volume: Volume) -> int:
    """An upper bound on the pixels whose rays can meet the domain: the bounding rectangle of the projected
    corners of the box (camera.pixel_rect); every pixel when the camera is inside or beside the box (a
    corner behind it)."""
    w, h = scene.width, scene.height
    try:
        cam = basis_of(scene.camera)
    except ValueError:
        return w * h
    rect = pixel_rect(cam, volume.world_corners(), w, h)
    if rect is None:
        return w * h
    col0, row0, col1, row1 = rect
    return (col1 - col0) * (row1 - row0)


def tf_key(scene: Scene, volume: Volume) -> str:
    tf = scene.transfer_function
    return _tf_tables(_points(tf.color), _points(tf.opacity), _range(volume), volume.data.dtype.kind)[0]


# A drag repeats the transfer function frame after frame: its key, lookup table and pieces are made once
# per (TF, data range, dtype kind) and shared by the plans (read-only arrays). Building the table took
# ~1 ms a request, the largest part of an 8x8 frame's cost outside the GL render (docs/performance.md,
# "The per-request fixed cost").
TF_TABLES_KEPT = 64


def _points(points) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(float(v) for v in p) for p in points)


def _range(volume: Volume) -> tuple[float, float]:
    return (float(volume.value_range[0]), float(volume.value_range[1]))


@functools.lru_cache(maxsize=TF_TABLES_KEPT)
def _tf_tables(color, opacity, value_range: tuple[float, float], kind: str) -> tuple[str, TransferTable]:
    blob = json.dumps([color, opacity, value_range, kind], sort_keys=True)
    key = hashlib.sha256(blob.encode()).hexdigest()[:24]
    table = build_table(color, opacity, value_range, integer_data=kind in "iu")
    table.rgba.setflags(write=False)  # shared by every plan of this TF
    return key, table


@functools.lru_cache(maxsize=TF_TABLES_KEPT)
def _pieces(color, opacity) -> Pieces:
    return tf_pieces(color, opacity)


@functools.lru_cache(maxsize=TF_TABLES_KEPT)
def _color_at(color, opacity, value: float) -> tuple[float, float, float]:
    return tuple(float(c) for c in evaluate(color, opacity, [value])[0, :3])


def build_plan(scene: Scene, volume: Volume, settings: Settings,
               label_volume: Volume | None = None) -> RenderPlan:
    """Everything the GL thread needs to draw this scene; raises InvalidRequest on limits. It builds the
    TF (and label) tables and checks limits over the frame: call it off the event loop
    (RenderService.plan)."""
    given = scene.sample_distance is not None
    plain_d = default_sample_distance(volume, settings.max_samples_per_ray)
    d = float(scene.sample_distance) if given else plain_d
    tf = scene.transfer_function
    color, opacity = _points(tf.color), _points(tf.opacity)
    key, table = _tf_tables(color, opacity, _range(volume), volume.data.dtype.kind)  # cached per TF
    pre = use_preintegration(scene, volume)
    shaded = scene.shading is not None and (
        scene.mode == "isosurface" or (scene.mode == "composite" and scene.volume_model != "absorption")
    )  # absorption shows no colour; MIP, MinIP and average have no surface
    levels = step_key = per_ray = None

    def shadow_step_at(d: float) -> float | None:  # the shadow rays' step beside a primary step d
        return max(d, plain_d) if shaded and scene.casts_shadows else None

    def counted_shadow_step(d: float) -> float | None:  # shadow rays per sample (not the light volume's)
        return None if scene.shadow_method == "volume" and shadowed_composite(scene) else shadow_step_at(d)

    if adaptive_applies(scene):  # the client left the step to the service and gave an error target
        d, levels, step_key = adaptive_steps(scene, volume, settings, d, table, key, pre, shaded)
    elif not given and shadowed_composite(scene):
        d = default_sample_distance(volume, settings.max_samples_per_ray, SHADOW_SAMPLES_PER_VOXEL)
        try:
            per_ray = check_limits(scene, volume, settings, d, given, counted_shadow_step(d))
        except InvalidRequest:  # over the per-frame limit at the finer step: the plain default's check
            d = plain_d
    if per_ray is None:
        per_ray = check_limits(scene, volume, settings, d, given, counted_shadow_step(d))
    width, height = render_size(scene)
    still_shadow_step = shadow_step_at(d)  # the light volume's, in every quality (one volume for both)
    if scene.quality == "interactive" and not given and levels is None:
        d *= INTERACTIVE_STEP
        plain_d *= INTERACTIVE_STEP

    g = volume.geometry
    try:
        cam = basis_of(scene.camera)
    except ValueError as exc:
        raise InvalidRequest(str(exc)) from None
    vmin, vmax = volume.value_range
    iso = scene.iso_value if scene.iso_value is not None else 0.0
    pieces = _pieces(color, opacity) if pre else None  # server/core/preintegration.py
    per_ray_at_d = math.ceil(domain_diagonal(volume) / d) + 1  # the primary march's worst case
    plan = RenderPlan(
        volume_id=volume.id,
        domain=Domain(tuple(int(n) for n in volume.dims), g.index_to_world_matrix(), tuple(g.spacing),
                      (float(vmin), float(vmax)), volume.data.dtype.name),
        mode=scene.mode,
        volume_model=scene.volume_model,
        interpolation=scene.interpolation,
        integrator="preintegrated" if pre else "trapezoid",
        shading=scene.shading if shaded else None,
        camera=cam,
        width=width,
        height=height,
        output_size=(scene.width, scene.height) if (width, height) != (scene.width, scene.height) else None,
        sample_distance=d,
        max_steps=settings.max_samples_per_ray,
        max_samples_per_ray=per_ray,
        subpixel_offsets=subpixel_offsets(scene.samples_per_pixel),
        background=tuple(float(c) for c in scene.background),
        jitter=use_jitter(scene),
        termination=termination_of(scene, levels is not None),
        unit_distance=float(tf.unit_distance),
        iso_value=float(iso),
        iso_color=_color_at(color, opacity, float(iso)),
        gradient_epsilon=GRADIENT_EPSILON_REL * max(abs(vmin), abs(vmax)) / max(g.spacing),
        tf_key=key,
        tf_table=table,
        tf_opacity=tuple(tuple(p) for p in tf.opacity),
        preint_key=f"{key}:pieces" if pre else None,
        preint_pieces=pieces,
        clip=clip_of(scene, volume),
        **gradient_opacity_of(scene),
        labels=labels_of(scene, volume, label_volume),
        light=light_of(scene, cam) if shaded else None,
        shadow_step=shadow_step_at(d),
        step_levels=levels,
        step_key=step_key,
        refine_threshold=(REFINE_THRESHOLD * scene.error_target if levels is not None and
                          (width, height) != (scene.width, scene.height) else None),
        shadow_max_samples=shadow_sample_cap(per_ray_at_d, scene.samples_per_pixel,
                                             per_ray_at_d if scene.mode == "composite" else 1),
    )
    if still_shadow_step is not None and shadowed_composite(scene) and scene.shadow_method == "volume":
        # the light volume marches at the still frame's shadow step whatever the quality: an interactive
        # orbit and the still frame after it read the same volume
        lv = light_volume_of(scene, volume, dataclasses.replace(plan, shadow_step=still_shadow_step))
    else:
        lv = None
    if lv is not None:
        check_light_volume(volume, settings, lv, still_shadow_step)
        plan = dataclasses.replace(plan, light_volume=lv, shadow_step=still_shadow_step)
    elif counted_shadow_step(d) is None and shadow_step_at(d) is not None:  # too large: shadow rays after all
        check_limits(scene, volume, settings, d, given, shadow_step_at(d))
    return plan


def shadow_sample_cap(per_ray: int, samples_per_pixel: int, shadow_rays: int) -> int:
    """The most samples one shadow ray may take (see LOOP_ITERATIONS): what is left of the loop budget
    after the primary rays of a pixel, shared among the shadow rays each of them may cast (composite: one
    per sample; isosurface: one, from the hit)."""
    budget = LOOP_ITERATIONS * LOOP_SHARE / samples_per_pixel - PRIMARY_ITERATIONS_PER_SAMPLE * per_ray
    return max(8, int((budget / shadow_rays - 2) / SHADOW_ITERATIONS_PER_SAMPLE))


def shadowed_composite(scene: Scene) -> bool:
    """A composite whose shading takes the light's transmittance (SHADOW_SAMPLES_PER_VOXEL applies)."""
    return (scene.casts_shadows and scene.mode == "composite"
            and scene.volume_model != "absorption")


def termination_of(scene: Scene, adaptive: bool) -> float:
    """The composite march's early-termination threshold: from the error target where it chooses the
    steps (`adaptive`), else by quality (an error_target that does not choose the steps changes nothing)."""
    if adaptive:
        return min(max(TERMINATION_SHARE * scene.error_target, EARLY_TERMINATION), INTERACTIVE_TERMINATION)
    return INTERACTIVE_TERMINATION if scene.quality == "interactive" else EARLY_TERMINATION


def adaptive_applies(scene: Scene) -> bool:
    """Whether the frame's step is chosen per brick from `error_target`: only where the client left the
    sample distance to the service, in the modes the error model covers (composite, MIP, MinIP), and not
    with gradient opacity or segments (they change alpha point by point, which the model does not see)."""
    return (scene.error_target is not None and scene.sample_distance is None and scene.mode in ADAPTIVE_MODES
            and scene.gradient_opacity is None and scene.labels is None)


_stats: LRUCache = LRUCache(ADAPTIVE_STATS_KEPT)
_stats_lock = threading.Lock()  # plans are built on worker threads


def brick_stats_of(volume: Volume) -> adaptive.BrickStats:
    """The volume's per-brick statistics (server/core/adaptive.py), once per volume and frame."""
    key = (volume.id, volume.frame, volume.checksum, volume.data.shape)
    with _stats_lock:
        hit = _stats.get(key)
    if hit is None:
        hit = adaptive.brick_stats(volume.data, volume.geometry.spacing)
        with _stats_lock:
            _stats[key] = hit
    return hit


_steps: LRUCache = LRUCache(TF_TABLES_KEPT)  # a drag repeats (volume, TF, target): the grid is made once


def adaptive_steps(scene: Scene, volume: Volume, settings: Settings, d: float, table: TransferTable,
                   table_key: str, preintegrated: bool, shaded: bool) -> tuple[float, np.ndarray, str]:
    """(the finest step used, the per-brick levels above it, their key) for the scene's error target, on
    the ladder d 2^j (d the default step): j from adaptive.FINEST (raised while the per-ray limit needs)
    up to one brick of the smallest spacing."""
    shading = (scene.shading.diffuse, scene.shading.specular, scene.shading.shininess) if shaded else None
    key = (volume.id, volume.frame, volume.checksum, table_key, scene.transfer_function.unit_distance,
           scene.error_target, scene.mode, preintegrated, shading, d, settings.max_samples_per_ray)
    with _stats_lock:
        hit = _steps.get(key)
    if hit is None:
        hit = _adaptive_steps(scene, volume, settings, d, table, preintegrated, shading)
        with _stats_lock:
            _steps[key] = hit
    return hit


def _adaptive_steps(scene: Scene, volume: Volume, settings: Settings, d: float, table: TransferTable,
                    preintegrated: bool, shading) -> tuple[float, np.ndarray, str]:
    model = adaptive.error_model(
        brick_stats_of(volume),
        adaptive.tf_slopes(table.rgba, table.lo, table.resolution, scene.transfer_function.unit_distance,
                           scene.mode),
        scene.mode, "preintegrated" if preintegrated else "trapezoid", shading)
    diag = domain_diagonal(volume)
    finest = diag / (settings.max_samples_per_ray - 1)
    j_lo = adaptive.FINEST
    while d * 2.0**j_lo < finest * (1 - 1e-9):
        j_lo += 1
    j_hi = max(j_lo, math.floor(math.log2(adaptive.BRICK * min(volume.geometry.spacing) / d) + 1e-9))
    exps = adaptive.step_exponents(model, d, adaptive.budget(scene.error_target, model), j_lo, j_hi)
    j_min = int(exps.min())
    levels = np.ascontiguousarray(exps - j_min, dtype=np.uint8)
    levels.setflags(write=False)  # shared by the plans of this (volume, TF, target)
    key = "steps:" + hashlib.sha256(levels.tobytes() + repr(levels.shape).encode()).hexdigest()[:24]
    return d * 2.0**j_min, levels, key


def light_of(scene: Scene, cam: CameraBasis) -> tuple[tuple[float, ...], tuple[float, ...]] | None:
    """The contract's (L, H) of `scene.light`: L = -normalize(direction), V = -forward, H = normalize(L + V);
    where L = -V exactly (a light shining straight at the camera) H is undefined and taken as L. None
    without `light`."""
    if scene.light is None:
        return None
    d = np.asarray(scene.light.direction, dtype=np.float64)
    light = -d / np.linalg.norm(d)
    h = light - np.asarray(cam.forward, dtype=np.float64)
    norm = float(np.linalg.norm(h))
    h = h / norm if norm > 1e-12 else light
    return tuple(float(c) for c in light), tuple(float(c) for c in h)


def render_size(scene: Scene) -> tuple[int, int]:
    """The ray-cast frame's (width, height): the scene's, times its resolution scale (null: 1 for a still
    frame, INTERACTIVE_SCALE for an interactive one), rounded up; at least one pixel."""
    scale = scene.resolution_scale
    if scale is None:
        scale = INTERACTIVE_SCALE if scene.quality == "interactive" else 1.0
    return tuple(max(1, math.ceil(n * scale - 1e-9)) for n in (scene.width, scene.height))


def use_jitter(scene: Scene) -> bool:
    """The scene's `jitter` (null = DEFAULT_JITTER); composite only (the other modes refine their result
    between samples, so the sample grid leaves no rings there)."""
    if scene.mode != "composite":
        return False
    asked = scene.jitter
    return DEFAULT_JITTER if asked is None else bool(asked)


def preintegration_applies(mode: str, volume_model: str) -> bool:
    """Pre-integrated segments exist for these (the emission model keeps the trapezoid)."""
    return mode == "composite" and volume_model in ("emission_absorption", "absorption")


def gradient_opacity_of(scene: Scene) -> dict:
    """Composite's gradient-opacity table: G over [first g, last g] (constant beyond, as the table's
    texture coordinate clamps), sampled and exact at its points like a TF (server/core/transfer.py)."""
    points = scene.gradient_opacity
    if points is None or scene.mode != "composite":
        return {}
    g = [p[0] for p in points]
    lo, hi = (g[0], g[-1]) if g[-1] > g[0] else (g[0] - 0.5, g[0] + 0.5)
    table = build_table([[g[0], 0.0, 0.0, 0.0]], points, (float(lo), float(hi)), integer_data=False)
    key = "gop:" + hashlib.sha256(json.dumps(points).encode()).hexdigest()[:24]
    return {"gradient_opacity": table, "gradient_opacity_key": key}


def use_preintegration(scene: Scene, volume: Volume) -> bool:
    """The scene's `preintegration`, where the mode and model have it; null = DEFAULT_PREINTEGRATION, or
    when that is None, whether the TF is sharp for this volume's data range. Never with gradient opacity
    or segments: they change alpha point by point, which a segment integrated over the TF's pieces
    between two sample values cannot hold, so those scenes take the trapezoid whatever they ask."""
    if not preintegration_applies(scene.mode, scene.volume_model):
        return False
    if scene.labels is not None or scene.gradient_opacity is not None:
        return False
    asked = scene.preintegration
    if asked is not None:
        return bool(asked)
    if DEFAULT_PREINTEGRATION is not None:
        return DEFAULT_PREINTEGRATION
    return tf_is_sharp(scene.transfer_function.opacity, volume.value_range)
