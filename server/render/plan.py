"""A render request turned into what the GL thread needs: program #defines, uniforms, the TF table, limits.

Pure numpy (no GL), so it runs in the request handler and the GL thread only draws. Also the ONE place of
the default sample distance and of the limits a scene is checked against (422 naming field and limit).
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from server.config import Settings
from server.core.camera import basis_of, subpixel_offsets
from server.core.preintegration import PreintegratedTable, cached_table, table_key, tf_is_sharp
from server.core.scene import Scene
from server.core.transfer import TransferTable, build_table, evaluate
from server.errors import InvalidRequest
from server.render.shaders import preintegration_applies, variant
from server.volumes.model import Volume

# Default sample distance (scene.sample_distance = null): the smallest spacing / this, i.e. two samples
# per voxel along the finest axis (Nyquist for the trilinear reconstruction along that axis), made
# coarser only when a ray could otherwise exceed max_samples_per_ray (the header says what was used).
# Tune it here from the speed-vs-error benchmark.
DEFAULT_SAMPLES_PER_VOXEL = 2.0

# The gradient counts as vanishing (shading falls back to min(c (ambient + diffuse), 1)) when
# |grad v| (world) <= GRADIENT_EPSILON_REL * max|v| / max(spacing): a change of one millionth of the
# data's magnitude per voxel. The gradient comes from exactly fetched samples, so a constant region has
# exactly 0; the threshold sits ~10x above float32 rounding of differences of values near max|v|.
GRADIENT_EPSILON_REL = 1e-6

MAX_SPP = 64  # the shader's u_offsets array

# `quality: "interactive"` (a Scene extension; "still", the default, is the exact frame): the frame is
# rendered at INTERACTIVE_SCALE of the resolution per axis and upscaled bilinearly on the GPU, and the
# default sample distance is INTERACTIVE_STEP times coarser. `resolution_scale` (another extension) sets
# the fraction for either quality (0.125 to 1, the schema's bounds). Shading keeps the
# exact gradient: precomputed gradients were measured NOT to lower the error at equal time on the real MRI
# (docs/performance.md), and removed.
INTERACTIVE_SCALE = 0.5
INTERACTIVE_STEP = 2.0

# Composite (emission_absorption, absorption) with `"preintegration": null` integrates segments with a
# pre-integrated TF table when the TF is sharp (a step or an opacity piece narrower than a tenth of the
# data range: server/core/preintegration.py, tf_is_sharp), else with the point-sampled trapezoid: the
# choice that gave the lower error at equal time in the benchmark (docs/accuracy.md). True / False here
# would force one for every null scene.
DEFAULT_PREINTEGRATION: bool | None = None

# Composite offsets each ray's sample grid by a deterministic per-pixel fraction of a step (raycast.frag,
# ray_jitter) unless the scene says `"jitter": false`: no wood-grain rings (docs/accuracy.md).
DEFAULT_JITTER = True

# Isosurface: samples whose FILTERED value is within this bound of the level are checked with the exact
# trilinear value (modes/isosurface.glsl). llvmpipe's R8 filter is off by up to 7.6e-3 of a cell's step
# (bench/texture_filter.py; tests/gl/test_texture_filter.py keeps it inside this margin): 8e-3 of the data
# range for 8-bit data; R16 and R32F filter exactly.
ISO_FILTER_MARGIN_8BIT = 8e-3


def default_sample_distance(volume: Volume, max_samples_per_ray: int | None = None) -> float:
    """min(spacing) / DEFAULT_SAMPLES_PER_VOXEL, coarsened only as far as the per-ray limit needs."""
    d = min(volume.geometry.spacing) / DEFAULT_SAMPLES_PER_VOXEL
    if max_samples_per_ray is not None:
        d = max(d, domain_diagonal(volume) / (max_samples_per_ray - 1) * (1 + 1e-12))
    return d


def domain_diagonal(volume: Volume) -> float:
    """World length of the domain's diagonal: no ray inside the domain is longer."""
    m = volume.geometry.index_to_world_matrix()[:3, :3]
    return float(np.linalg.norm(m @ (np.asarray(volume.dims, dtype=np.float64) - 1.0)))


@dataclass
class RenderPlan:
    volume_id: str
    width: int
    height: int
    sample_distance: float
    defines: dict[str, str | int]
    uniforms: dict[str, Any]
    tf_key: str
    tf_table: TransferTable
    max_samples_per_ray: int
    notes: dict[str, Any] = field(default_factory=dict)
    preint_key: str | None = None  # the pre-integrated table (composite with PREINTEGRATION), if any
    preint_table: PreintegratedTable | None = None
    tf_opacity: Any = None  # the TF's opacity points: the brick occupancy grid judges the exact TF too
    output_size: tuple[int, int] | None = None  # (width, height) to upscale to (resolution scale < 1)


def check_limits(scene: Scene, volume: Volume, settings: Settings, d: float, given: bool) -> int:
    """Refuse (InvalidRequest = 422) a scene over the service's limits; returns samples per ray (max)."""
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
    return per_ray


def covered_pixels(scene: Scene, volume: Volume) -> int:
    """An upper bound on the pixels whose rays can meet the domain: the bounding rectangle of the projected
    corners of the box (a convex box projects inside the hull of its corners), widened by a pixel for the
    sub-pixel offsets; every pixel when the camera is inside or beside the box (a corner behind it)."""
    w, h = scene.width, scene.height
    try:
        cam = basis_of(scene.camera)
    except ValueError:
        return w * h
    n = np.asarray(volume.dims, dtype=np.float64) - 1
    corners = volume.geometry.index_to_world(
        np.array([[a, b, c] for a in (0, n[0]) for b in (0, n[1]) for c in (0, n[2])])
    )
    v = corners - cam.position
    if cam.projection == "orthographic":
        x, y = v @ cam.right / cam.half_height, v @ cam.up / cam.half_height
    else:
        depth = v @ cam.forward
        if np.any(depth <= 0):
            return w * h
        x = v @ cam.right / (depth * cam.tan_half_fov)
        y = v @ cam.up / (depth * cam.tan_half_fov)
    cols = (x * h / w + 1) * w / 2 - 0.5  # the inverse of the contract's pixel -> (x, y)
    rows = (1 - y) * h / 2 - 0.5
    c0, c1 = max(math.floor(cols.min()) - 1, 0), min(math.ceil(cols.max()) + 1, w - 1)
    r0, r1 = max(math.floor(rows.min()) - 1, 0), min(math.ceil(rows.max()) + 1, h - 1)
    return max(c1 - c0 + 1, 0) * max(r1 - r0 + 1, 0)


def tf_key(scene: Scene, volume: Volume) -> str:
    tf = scene.transfer_function
    blob = json.dumps([tf.color, tf.opacity, volume.value_range, volume.data.dtype.kind], sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:24]


def build_plan(scene: Scene, volume: Volume, settings: Settings) -> RenderPlan:
    """Everything the GL thread needs for this scene; raises InvalidRequest on limits."""
    given = scene.sample_distance is not None
    d = (
        float(scene.sample_distance)
        if given
        else default_sample_distance(volume, settings.max_samples_per_ray)
    )
    per_ray = check_limits(scene, volume, settings, d, given)
    interactive = scene.quality == "interactive"
    width, height = render_size(scene)
    if interactive and not given:
        d *= INTERACTIVE_STEP

    g = volume.geometry
    m = g.index_to_world_matrix()
    inv = np.linalg.inv(m)
    try:
        cam = basis_of(scene.camera)
    except ValueError as exc:
        raise InvalidRequest(str(exc)) from None
    tf = scene.transfer_function
    integer_data = volume.data.dtype.kind in "iu"
    table = build_table(tf.color, tf.opacity, volume.value_range, integer_data=integer_data)
    offsets = np.zeros((MAX_SPP, 2))
    offsets[: scene.samples_per_pixel] = subpixel_offsets(scene.samples_per_pixel)
    vmin, vmax = volume.value_range
    shading = scene.shading
    iso = scene.iso_value if scene.iso_value is not None else 0.0

    uniforms: dict[str, Any] = {
        "u_dims": tuple(float(n) for n in volume.dims),
        "u_inv_dims": tuple(1.0 / float(n) for n in volume.dims),
        "u_value_bounds": (float(vmin), float(vmax)),
        "u_tf_affine": _split_affine(*table.coord_affine()),
        "u_value_norm": value_norm(vmin, vmax),
        "u_unit_distance": float(tf.unit_distance),
        "u_resolution": (float(width), float(height)),
        "u_orthographic": cam.projection == "orthographic",
        "u_eye": tuple((inv @ np.append(cam.position, 1.0))[:3]),
        "u_forward": tuple(cam.forward),
        "u_right": tuple(cam.right),
        "u_up": tuple(cam.up),
        "u_tan_half_fov": cam.tan_half_fov,
        "u_half_height": cam.half_height,
        "u_world_to_index": _mat3(inv[:3, :3]),
        "u_step": d,
        "u_max_steps": settings.max_samples_per_ray,
        "u_spp": scene.samples_per_pixel,
        "u_offsets": offsets,
        "u_background": tuple(float(c) for c in scene.background),
        "u_jitter": 1.0 if use_jitter(scene) else 0.0,
        "u_gradient_to_world": _mat3(np.linalg.inv(m[:3, :3]).T),
        # in units of u_value_norm; the renderer adds u_gradient_scale (it knows the texel format)
        "u_gradient_epsilon": GRADIENT_EPSILON_REL
        * max(abs(vmin), abs(vmax))
        * value_norm(vmin, vmax)
        / max(g.spacing),
        "u_light": tuple(-cam.forward),
        "u_ambient": shading.ambient if shading else 0.0,
        "u_diffuse": shading.diffuse if shading else 0.0,
        "u_specular": shading.specular if shading else 0.0,
        "u_shininess": shading.shininess if shading else 1.0,
        "u_iso_value": float(iso),
        "u_iso_margin": ISO_FILTER_MARGIN_8BIT * float(vmax - vmin) if volume.data.dtype.itemsize == 1 else 0.0,
        "u_iso_color": tuple(evaluate(tf.color, tf.opacity, [iso])[0, :3]),
    }
    key = tf_key(scene, volume)
    pre = use_preintegration(scene, volume)
    pre_table = None
    if pre:
        pre_table = cached_table(key, tf.color, tf.opacity, float(tf.unit_distance), d, volume.value_range,
                                 integer_data)
        uniforms["u_pi_affine"] = _split_affine(*pre_table.coord_affine())
    return RenderPlan(
        volume_id=volume.id,
        width=width,
        height=height,
        sample_distance=d,
        defines=variant(scene.mode, scene.volume_model, scene.interpolation, shading is not None, pre,
                        exact_values=volume.data.dtype.itemsize == 1),
        uniforms=uniforms,
        tf_key=key,
        tf_table=table,
        max_samples_per_ray=per_ray,
        preint_key=table_key(key, d, float(tf.unit_distance)) if pre else None,
        preint_table=pre_table,
        tf_opacity=tf.opacity,
        output_size=(scene.width, scene.height) if (width, height) != (scene.width, scene.height) else None,
    )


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


def use_preintegration(scene: Scene, volume: Volume) -> bool:
    """The scene's `preintegration`, where the mode and model have it; null = DEFAULT_PREINTEGRATION, or
    when that is None, whether the TF is sharp for this volume's data range."""
    if not preintegration_applies(scene.mode, scene.volume_model):
        return False
    asked = scene.preintegration
    if asked is not None:
        return bool(asked)
    if DEFAULT_PREINTEGRATION is not None:
        return DEFAULT_PREINTEGRATION
    return tf_is_sharp(scene.transfer_function.opacity, volume.value_range)


def value_norm(vmin: float, vmax: float) -> float:
    """A power of two close to 1 / max|v| that stays a normal float32 (values up to 2^128 map to <= 4)."""
    top = max(abs(vmin), abs(vmax))
    if top == 0.0:
        return 1.0
    return float(2.0 ** max(-math.ceil(math.log2(top)), -126))


def _split_affine(a: float, b: float) -> tuple[float, float, float]:
    """x * a + b as (x * a1) * a2 + b with a1 a power of two ~ sqrt(a): both factors are normal float32
    numbers even when a is not (a TF over values near 3e38 has a ~ 1e-39)."""
    a1 = 2.0 ** round(math.log2(a) / 2)
    return (a1, a / a1, b)


def _mat3(a: np.ndarray) -> tuple[float, ...]:
    """A 3x3 matrix as GLSL's column-major mat3 uniform expects it."""
    return tuple(float(v) for v in np.asarray(a, dtype=np.float64).T.reshape(-1))
