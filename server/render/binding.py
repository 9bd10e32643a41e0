"""The one room that turns a plan and the GPU resources into a program run: the variant, its uniforms and
its texture units.

A plan (server/render/plan.py) says what to draw in physical terms; this module decides HOW the raycast
shader draws it, and nowhere else does:
- the variant (the `#define`s of the march, shaders/common/march.glsl: mode, optical model, interpolation,
  shading, pre-integration, exact values, the corner texture, skipping), normalised so that fields that do not
  apply make no new program; `all_variants()` is every program a plan can ask for, `boot_variants()` the
  ones built before the service answers (the rest right after); `variant_name()` is what
  the response's X-Render-Variant header says;
- the march's stage, per host (`Settings.march`, VOXCAST_MARCH): the same variant runs as a fragment
  shader (shaders/raycast.frag) or as a compute shader (shaders/raycast.comp); the name says `compute`;
- the choices that depend on the GPU's representation of the data rather than on physics: the corner
  texture (when it fits the budget), exact values for 8-bit isosurfaces, the R8 filter margin, the value
  scale that keeps sums finite in float32, the split of affine maps into normal float32 factors;
- every uniform's value and every texture's unit.
Runs on the GL thread (it asks the texture cache for the volume's textures, made on first use).
"""

from __future__ import annotations

import hashlib
import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from server.core.camera import pixel_rect
from server.render.bricks import BRICK, skip_every
from server.render.label_bricks import (
    brick_reach,
    label_masked,
    label_may_mask,
    label_occupancy,
    mask_distance,
    unmasked_box,
)
from server.render.plan import ADAPTIVE_MODES, RenderPlan, preintegration_applies
from server.render.textures import TextureCache
from server.volumes.model import Volume, box_corners

# -- texture units ---------------------------------------------------------------------------------
VOLUME_UNIT = 0
TF_UNIT = 1
PREINT_UNIT = 2  # the TF's pieces (composite with PREINTEGRATION: exact segments)
CORNERS_UNIT = 3  # the corner texture (GRADIENT_CORNERS)
BRICK_OCCUPANCY_UNIT = 4
BRICK_RANGE_UNIT = 5
GRADIENT_OPACITY_UNIT = 6  # composite's G(|grad v|) table (GRADIENT_OPACITY)
SEGMENT_INDEX_UNIT = 8  # the label volume's segment-index texture (LABELS)
SEGMENTS_UNIT = 9  # the segments' looks (LABELS)
STEP_LEVELS_UNIT = 10  # the per-brick step levels (ADAPTIVE: error_target)
BRICK_MASKED_UNIT = 11  # MIP / MinIP / isosurface with LABELS: the bricks a segmentation masks whole
LIGHT_VOLUME_UNIT = 12  # the light-transmittance volume (LIGHT_VOLUME: shadow_method "volume")
# 7: the upscaler's low-resolution frame (server/render/upscale.py)
FRAME_IMAGE_UNIT = 0  # image unit of the compute path's output (shaders/raycast.comp: binding = 0)
LIGHT_VOLUME_IMAGE_UNIT = 1  # image unit the light volume's build stores into (shaders/lightvol.comp)

# The ray march's entry points (docs/architecture.md): one fragment per pixel, or one compute invocation
# per pixel (GL 4.3) writing an RGBA32F image. Per host; the frames agree within 1e-6.
MARCHES = ("fragment", "compute")

MAX_SPP = 64  # the shader's u_offsets array

# Isosurface: samples whose FILTERED value is within this bound of the level are checked with the exact
# trilinear value (modes/isosurface.glsl). llvmpipe's R8 filter is off by up to 7.6e-3 of a cell's step
# (bench/texture_filter.py; tests/gl/test_texture_filter.py keeps it inside this margin): 8e-3 of the data
# range for 8-bit data; R16 and R32F filter exactly.
ISO_FILTER_MARGIN_8BIT = 8e-3

# -- the variant set -------------------------------------------------------------------------------
MODES = {
    "composite": "MODE_COMPOSITE",
    "mip": "MODE_MIP",
    "minip": "MODE_MINIP",
    "average": "MODE_AVERAGE",
    "isosurface": "MODE_ISOSURFACE",
}
MODELS = {
    "emission_absorption": "MODEL_EMISSION_ABSORPTION",
    "emission": "MODEL_EMISSION",
    "absorption": "MODEL_ABSORPTION",
}
INTERPOLATIONS = {"linear": "INTERP_LINEAR", "nearest": "INTERP_NEAREST"}

Defines = dict[str, str | int]


def variant(mode: str, volume_model: str, interpolation: str, shading: bool,
            preintegration: bool = False, exact_values: bool = False) -> Defines:
    """The #defines of a scene, normalised so that fields that do not apply do not make new programs.
    `preintegration` applies to composite's emission_absorption and absorption models only
    (modes/composite.glsl); elsewhere it is dropped. `exact_values` (8-bit data, whose texture filter is
    ~8-bit precise) makes the linear isosurface decide with exact trilinear values (modes/isosurface.glsl)
    and the pre-integrated composite integrate between exact trilinear values (common/volume.glsl: its
    segments resolve TF features of any width, so a filter off by 0.07 data units on a 17-unit cell
    already cost 2e-2 RMSE on 1-unit spikes, tests/gl/test_sharp_tf.py)."""
    d: Defines = {"MODE": MODES[mode], "INTERPOLATION": INTERPOLATIONS[interpolation]}
    if mode == "composite":
        d["MODEL"] = MODELS[volume_model]
        shading = shading and volume_model != "absorption"  # absorption shows no colour
        if preintegration and preintegration_applies(mode, volume_model):
            d["PREINTEGRATION"] = 1
    d["SHADING"] = int(shading and mode in ("composite", "isosurface"))
    if exact_values and interpolation == "linear" and (mode == "isosurface" or d.get("PREINTEGRATION")):
        d["EXACT_VALUES"] = 1
    return d


def corners_variant(defines: Defines, itemsize: int) -> Defines | None:
    """The twin of a composite variant that reads the corner texture (GRADIENT_CORNERS, common/volume.glsl;
    chosen in `bind` when that texture fits the GPU budget), for data of `itemsize` bytes a sample:
    shaded composites (the exact gradient from 2 fetches; trapezoidal ones exact linear values too), and
    unshaded trapezoidal linear composites of 8-bit data (exact linear values, where llvmpipe's filter has
    ~8-bit weights: 15 % faster at the default step, docs/performance.md; for 16-bit data it measured
    5-14 % slower), pre-integrated composites with EXACT_VALUES (the same 8 samples from 2 fetches
    instead of 8), and gradient opacity (a gradient at every visible sample, as shading: the CT bench's
    unshaded scene 1.51x -> 1.09x its cost without the field, docs/performance.md). None for every other
    variant (an isosurface takes one gradient per pixel: not worth
    the memory)."""
    if defines.get("MODE") != MODES["composite"]:
        return None
    exact_values = defines["INTERPOLATION"] == INTERPOLATIONS["linear"] and (
        not defines.get("PREINTEGRATION") or bool(defines.get("EXACT_VALUES")))
    gradient = defines.get("SHADING") or defines.get("GRADIENT_OPACITY")  # a gradient at visible samples
    if not gradient and not (itemsize == 1 and exact_values):
        return None
    return {**defines, "GRADIENT_CORNERS": 1}


def _v1_variants() -> list[Defines]:
    """The programs of scenes without v2 fields (43: 20, 6 pre-integrated composites and 3 with exact
    values for 8-bit data, 2 linear isosurfaces with exact values for 8-bit data, and the corner-texture
    twins of the 6 shaded composites, the 3 unshaded trapezoidal linear ones and the 3 exact-valued
    pre-integrated ones)."""
    seen: dict[tuple, Defines] = {}
    for mode, model, interp, shading, pre, exact in itertools.product(
        MODES, MODELS, INTERPOLATIONS, (False, True), (False, True), (False, True)
    ):
        d = variant(mode, model, interp, shading, pre, exact)
        for v in (d, corners_variant(d, 1)):
            if v is not None:
                seen.setdefault(tuple(sorted(v.items())), v)
    return list(seen.values())


def with_features(d: Defines, clip: bool = False, gradient_opacity: bool = False, labels: bool = False,
                  light: bool = False, shadows: bool = False, adaptive: bool = False) -> Defines:
    """A base variant with the v2 fields a plan uses, each a define compiled in only when used:
    CLIP (crop / planes), GRADIENT_OPACITY (composite only), LIGHT (a directional light: H differs from L;
    the headlight's programs stay as they are), SHADOWS, LABELS (composite skips with the segments' own
    grid, _bricks and label_bricks.py), ADAPTIVE (error_target's per-brick steps: composite, MIP, MinIP)."""
    d = dict(d)
    if clip:
        d["CLIP"] = 1
    if gradient_opacity and d["MODE"] == MODES["composite"]:
        d["GRADIENT_OPACITY"] = 1
    if light:
        d["LIGHT"] = 1
    if shadows:
        d["SHADOWS"] = 1
    if labels:
        d["LABELS"] = 1
    if adaptive:
        d["ADAPTIVE"] = 1
    return d


ADAPTIVE_DEFINES = tuple(MODES[m] for m in ADAPTIVE_MODES)


def all_variants() -> list[Defines]:
    """Every distinct program a plan can ask for: each v1 variant (_v1_variants) with every combination of
    the v2 fields its scene can have, by the plan's rules: a light (and shadows, which need it) only where
    the variant is shaded; gradient opacity only in composite; neither gradient opacity nor labels with
    pre-integration (plan.use_preintegration turns it off for them); unshaded gradient opacity also has
    a corner-texture twin; error_target's ADAPTIVE variants (126) and their REFINE twins (126); the
    shadowed composites' LIGHT_VOLUME twins (132, shadow_method "volume"). 784 programs; the GL tests
    compile all of them, the service the boot set at start-up and the rest right after (boot_variants)."""
    seen: dict[tuple, Defines] = {}
    for base in _v1_variants():
        composite = base["MODE"] == MODES["composite"]
        pre = bool(base.get("PREINTEGRATION"))
        lights = ((False, False), (True, False), (True, True)) if base["SHADING"] else ((False, False),)
        switches = itertools.product((False, True), (False, True), (False, True), lights)
        for clip, gop, labels, (light, shadows) in switches:
            if (gop and not composite) or ((gop or labels) and pre):
                continue
            d = with_features(base, clip, gop, labels, light, shadows)
            seen.setdefault(tuple(sorted(d.items())), d)
            twin = corners_variant(d, 1) if gop and "GRADIENT_CORNERS" not in d else None
            if twin is not None:  # unshaded gradient opacity reads the corner texture too
                seen.setdefault(tuple(sorted(twin.items())), twin)
            if base["MODE"] in ADAPTIVE_DEFINES and not (gop or labels):  # plan.adaptive_applies
                d = with_features(base, clip, gop, labels, light, shadows, adaptive=True)
                seen.setdefault(tuple(sorted(d.items())), d)
                d = {**d, "REFINE": 1}  # its output-size pass at reduced resolution (refine_binding)
                seen.setdefault(tuple(sorted(d.items())), d)
    for d in list(seen.values()):  # a shadowed composite's light-volume twin (shadow_method "volume")
        if d.get("SHADOWS") and d["MODE"] == MODES["composite"]:
            twin = {**d, "LIGHT_VOLUME": 1}
            seen.setdefault(tuple(sorted(twin.items())), twin)
    return list(seen.values())


def boot_variants() -> list[Defines]:
    """The programs built before the service answers (a shader bug fails the boot): the 43 of scenes
    without v2 fields, what every v1 client and the page's default views draw. The other 741 (the v2
    fields' combinations) would take ~15x the boot's CPU again on llvmpipe (docs/performance.md, "Shader
    variants"); the service builds them on the GL thread right after boot, between renders
    (Renderer.compile_next), so a v2 scene rarely finds its program unbuilt."""
    return _v1_variants()


def variant_name(defines: Defines, march: str = "fragment") -> str:
    """A short, stable name of a variant (the X-Render-Variant header): mode, then composite's model,
    interpolation, and the switches that are on, joined by '/', e.g.
    `composite/emission_absorption/linear/shaded/corners`; last `compute` when the compute path ran it
    (the fragment path, the default, adds nothing: its names are those of v1)."""
    parts = [next(k for k, v in MODES.items() if v == defines["MODE"])]
    if "MODEL" in defines:
        parts.append(next(k for k, v in MODELS.items() if v == defines["MODEL"]))
    parts.append(next(k for k, v in INTERPOLATIONS.items() if v == defines["INTERPOLATION"]))
    for define, word in (("SHADING", "shaded"), ("PREINTEGRATION", "preintegrated"),
                         ("EXACT_VALUES", "exact-values"), ("GRADIENT_CORNERS", "corners"), ("CLIP", "clip"),
                         ("GRADIENT_OPACITY", "gradient-opacity"), ("LABELS", "labels"),
                         ("LIGHT", "light"), ("SHADOWS", "shadows"), ("LIGHT_VOLUME", "light-volume"),
                         ("ADAPTIVE", "adaptive"),
                         ("REFINE", "refined")):
        if defines.get(define):
            parts.append(word)
    if defines.get("SKIP", 1) == 0:
        parts.append("no-skip")
    if march == "compute":
        parts.append("compute")
    return "/".join(parts)


def plan_variant(plan: RenderPlan) -> Defines:
    """The plan's variant before the corner texture's choice (which needs the GPU budget: `bind`)."""
    d = variant(plan.mode, plan.volume_model, plan.interpolation, plan.shading is not None,
                plan.integrator == "preintegrated", exact_values=np.dtype(plan.domain.dtype).itemsize == 1)
    d = with_features(d, clip=plan.clip is not None, gradient_opacity=plan.gradient_opacity is not None,
                      labels=plan.labels is not None, light=plan.light is not None,
                      shadows=plan.shadow_step is not None)
    if not plan.skip_empty_space:
        d["SKIP"] = 0
    if plan.step_levels is not None and plan.skip_empty_space:
        d["ADAPTIVE"] = 1  # per-brick steps (error_target): the march reads the step-level grid per brick
    return d


def skips(defines: Defines) -> bool:
    """Whether the variant marches with the brick grids (common/bricks.glsl: average never skips)."""
    return defines.get("SKIP", 1) != 0 and defines["MODE"] != MODES["average"]


# -- numbers as the shader takes them --------------------------------------------------------------
def value_norm(vmin: float, vmax: float) -> float:
    """A power of two close to 1 / max|v| that stays a normal float32 (values up to 2^128 map to <= 4)."""
    top = max(abs(vmin), abs(vmax))
    if top == 0.0:
        return 1.0
    return float(2.0 ** max(-math.ceil(math.log2(top)), -126))


def split_affine(a: float, b: float) -> tuple[float, float, float]:
    """x * a + b as (x * a1) * a2 + b with a1 a power of two ~ sqrt(a): both factors are normal float32
    numbers even when a is not (a TF over values near 3e38 has a ~ 1e-39)."""
    a1 = 2.0 ** round(math.log2(a) / 2)
    return (a1, a / a1, b)


def mat3(a: np.ndarray) -> tuple[float, ...]:
    """A 3x3 matrix as GLSL's column-major mat3 uniform expects it."""
    return tuple(float(v) for v in np.asarray(a, dtype=np.float64).T.reshape(-1))


def extremum_bounds(plan: RenderPlan) -> tuple[float, float]:
    """u_value_bounds: MIP stops once its maximum reaches the upper bound, MinIP once its minimum reaches
    the lower one (and neither refines it then), because nothing further can change the pixel: the data's
    range, and (with the brick skipping: plan.skip_empty_space; tests compare without) where the TF table
    turns constant, past which every extreme gives the same colour and alpha (a windowed MIP stops at the
    first sample above its window)."""
    vmin, vmax = plan.domain.value_range
    lo, hi = float(vmin), float(vmax)
    if plan.mode in ("mip", "minip") and plan.skip_empty_space:
        tf_lo, tf_hi = plan.tf_table.constant_ends
        lo, hi = max(lo, tf_lo), min(hi, tf_hi)
    return lo, hi


def plan_uniforms(plan: RenderPlan) -> dict[str, Any]:
    """The uniforms that follow from the plan alone (no GPU resource)."""
    dom, cam = plan.domain, plan.camera
    m = dom.index_to_world
    inv = np.linalg.inv(m)
    vmin, vmax = dom.value_range
    norm = value_norm(vmin, vmax)
    offsets = np.zeros((MAX_SPP, 2))
    offsets[: plan.samples_per_pixel] = plan.subpixel_offsets
    shading = plan.shading
    uniforms: dict[str, Any] = {
        "u_dims": tuple(float(n) for n in dom.dims),
        "u_inv_dims": tuple(1.0 / float(n) for n in dom.dims),
        "u_value_bounds": extremum_bounds(plan),
        "u_tf_affine": split_affine(*plan.tf_table.coord_affine()),
        "u_value_norm": norm,
        "u_zero": 0,  # ROLLED(n), common/defines.glsl
        "u_unit_distance": float(plan.unit_distance),
        "u_resolution": (float(plan.width), float(plan.height)),
        "u_orthographic": cam.projection == "orthographic",
        "u_eye": tuple((inv @ np.append(cam.position, 1.0))[:3]),
        "u_forward": tuple(cam.forward),
        "u_right": tuple(cam.right),
        "u_up": tuple(cam.up),
        "u_tan_half_fov": cam.tan_half_fov,
        "u_half_height": cam.half_height,
        "u_world_to_index": mat3(inv[:3, :3]),
        "u_step": plan.sample_distance,
        "u_max_steps": plan.max_steps,
        "u_spp": plan.samples_per_pixel,
        "u_offsets": offsets,
        "u_background": plan.background,
        "u_jitter": 1.0 if plan.jitter else 0.0,
        "u_termination": plan.termination,
        "u_gradient_to_world": mat3(np.linalg.inv(m[:3, :3]).T),
        # in units of u_value_norm; u_gradient_scale (bind) adds the texel format's scale
        "u_gradient_epsilon": plan.gradient_epsilon * norm,
        "u_light": plan.light[0] if plan.light is not None else tuple(-cam.forward),  # L; headlight -forward
        "u_ambient": shading.ambient if shading else 0.0,
        "u_diffuse": shading.diffuse if shading else 0.0,
        "u_specular": shading.specular if shading else 0.0,
        "u_shininess": shading.shininess if shading else 1.0,
        "u_iso_value": plan.iso_value,
        "u_iso_margin": (ISO_FILTER_MARGIN_8BIT * float(vmax - vmin)
                         if np.dtype(dom.dtype).itemsize == 1 else 0.0),
        "u_iso_color": plan.iso_color,
    }
    if plan.preint_pieces is not None:
        uniforms["u_piece_count"] = plan.preint_pieces.count
    if plan.gradient_opacity is not None:
        a, b = plan.gradient_opacity.coord_affine()
        uniforms["u_gop_affine"] = split_affine(a / norm, b)  # the shader's |g| is times u_value_norm
    if plan.light is not None:
        uniforms["u_half"] = plan.light[1]
    if plan.shadow_step is not None:
        light = np.asarray(plan.light[0] if plan.light is not None else -cam.forward)
        uniforms.update(u_light_dir=tuple(inv[:3, :3] @ light), u_shadow_step=plan.shadow_step,
                        u_shadow_max_samples=plan.shadow_max_samples)
    if plan.clip is not None:
        planes = np.zeros((6, 4))
        if plan.clip.planes:
            planes[: len(plan.clip.planes)] = plan.clip.planes
        uniforms.update(u_crop_lo=plan.clip.lo, u_crop_hi=plan.clip.hi, u_clip_count=len(plan.clip.planes),
                        u_clip_planes=planes)
    return uniforms


# -- binding ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Binding:
    """What one frame runs: the program's defines, its stage (`march`) and name, uniform values, textures
    by unit."""

    defines: Defines
    name: str
    uniforms: dict[str, Any]
    textures: dict[int, Any]  # unit -> moderngl texture
    march: str = "fragment"  # MARCHES: the stage that runs the program
    # the pixels that can show the volume, (x0, y0, x1, y1) in GL window coordinates of the frame (columns
    # [x0, x1), rows [y0, y1) from the BOTTOM); the renderer marches only those, over the background it
    # cleared (the fragment path scissors its draw to them, the compute path dispatches only their work
    # groups, from u_rect_lo / u_rect_hi). None: every pixel.
    rect: tuple[int, int, int, int] | None = None


def bind(plan: RenderPlan, volume: Volume, textures: TextureCache, table_texture,
         march: str = "fragment", origin: tuple[int, int] = (0, 0), light_volume=None) -> Binding:
    """The program, uniforms and textures of one frame of `plan` (GL thread). `table_texture(key, rgba)`
    gives a TF table's texture (the renderer's cache); `march` is the host's stage (Settings.march): the
    same defines, uniforms and textures on both. `origin`: where the fragment path's frame starts in its
    target (the renderer's tile centring, server/render/centre.py). `light_volume(plan.light_volume,
    build)` gives the light-transmittance volume's texture, built (once per its key) by running `build`
    (a Binding of shaders/lightvol.comp), or None where the context cannot (the frame then marches
    shadow rays)."""
    vol = textures.get(volume)
    defines = plan_variant(plan)
    units: dict[int, Any] = {VOLUME_UNIT: vol.texture,
                             TF_UNIT: table_texture(plan.tf_key, plan.tf_table.rgba)}
    twin = corners_variant(defines, volume.data.dtype.itemsize)
    if twin is not None and (corners := textures.corners(volume)) is not None:
        defines = twin  # a cell's 8 samples in 2 fetches
        units[CORNERS_UNIT] = corners
    if plan.preint_pieces is not None:  # values scaled as the shader's (u_value_norm, a power of two)
        units[PREINT_UNIT] = table_texture(plan.preint_key,
                                           plan.preint_pieces.texture(value_norm(*plan.domain.value_range)))
    if plan.gradient_opacity is not None:
        units[GRADIENT_OPACITY_UNIT] = table_texture(plan.gradient_opacity_key, plan.gradient_opacity.rgba)
    label_uniforms = {}
    if plan.labels is not None:
        lab = plan.labels
        units[SEGMENT_INDEX_UNIT], scale = textures.segment_index(lab.volume, lab.labels)
        looks = np.concatenate([np.zeros((1, 4), np.float32), lab.looks])  # row 0: not listed
        looks_key = "seg:" + hashlib.sha256(looks.tobytes()).hexdigest()[:24]
        units[SEGMENTS_UNIT] = table_texture(looks_key, looks)
        label_uniforms = {
            "u_segment_index": SEGMENT_INDEX_UNIT,
            "u_segments": SEGMENTS_UNIT,
            "u_index_scale": scale,
            "u_to_label_m": mat3(lab.to_label[:3, :3]),
            "u_to_label_b": tuple(float(v) for v in lab.to_label[:3, 3]),
            "u_label_dims": tuple(float(n) for n in lab.volume.dims),
            "u_outside_segment": lab.outside + 1,
        }
    uniforms = plan_uniforms(plan)
    uniforms.update(label_uniforms)
    uniforms.update(
        u_gop=GRADIENT_OPACITY_UNIT,
        u_value_affine=vol.value_affine,
        u_volume=VOLUME_UNIT,
        u_tf=TF_UNIT,
        u_pieces=PREINT_UNIT,
        u_corners=CORNERS_UNIT,
        u_gradient_scale=vol.value_affine[0] * uniforms["u_value_norm"],
    )
    if march == "compute":
        uniforms["u_frame"] = FRAME_IMAGE_UNIT  # the image the compute path stores into
    else:
        uniforms["u_origin"] = (float(origin[0]), float(origin[1]))  # raycast.frag: px = frag - origin
    if skips(defines):
        uniforms.update(_bricks(plan, volume, textures, defines, units))
        if plan.shadow_step is not None:  # the shadow rays skip with the same grids (common/shadow.glsl)
            uniforms["u_shadow_skip_every"] = skip_every(volume, plan.shadow_step, str(defines["MODE"]))
    lv = plan.light_volume
    if lv is not None and light_volume is not None:
        # the build marches a shadow ray per texel with this frame's defines and inputs; it is one ray per
        # invocation, so it may take the whole loop budget (lv.max_samples)
        build_uniforms = {**uniforms, "u_shadow_max_samples": lv.max_samples, "u_lv_size": lv.size,
                          "u_lv_factor": lv.factor, "u_light_volume_out": LIGHT_VOLUME_IMAGE_UNIT}
        tex = light_volume(lv, Binding(defines, "light-volume", build_uniforms, dict(units), "compute"))
        if tex is not None:
            defines = {**defines, "LIGHT_VOLUME": 1}
            units[LIGHT_VOLUME_UNIT] = tex
            uniforms.update(u_light_volume=LIGHT_VOLUME_UNIT, u_lv_factor=lv.factor,
                            u_lv_inv_size=tuple(1.0 / n for n in lv.size))
    rect = _frame_rect(plan, uniforms)
    if rect is not None:  # rows from the top (the contract's) to GL's window rows, from the bottom
        col0, row0, col1, row1 = rect
        rect = (col0, plan.height - row1, col1, plan.height - row0)
    if march == "compute":  # raycast.comp: invocation (x, y) marches window pixel u_rect_lo + (x, y)
        x0, y0, x1, y1 = rect or (0, 0, plan.width, plan.height)
        uniforms.update(u_rect_lo=(x0, y0), u_rect_hi=(x1, y1))
    return Binding(defines, variant_name(defines, march), uniforms, units, march, rect)


def _frame_rect(plan: RenderPlan, uniforms: dict[str, Any]) -> tuple[int, int, int, int] | None:
    """The pixels whose rays can meet the box that can ever change a pixel (the march's tight bounds,
    u_visible_lo/hi: for composite the bricks the TF can make visible, for the isosurface the bricks its
    level can cross, else the domain); a ray that misses it returns the background with alpha 0, which
    the renderer clears the frame to (the fragment path's MISS_EXIT discards such pixels inside it too;
    the compute path stores them)."""
    lo = uniforms.get("u_visible_lo", (0.0, 0.0, 0.0))
    hi = uniforms.get("u_visible_hi", tuple(float(n - 1) for n in plan.domain.dims))
    if any(a > b for a, b in zip(lo, hi, strict=True)):
        return (0, 0, 0, 0)  # nothing can be visible
    m = plan.domain.index_to_world
    return pixel_rect(plan.camera, box_corners(lo, hi) @ m[:3, :3].T + m[:3, 3], plan.width, plan.height)


def _bricks(plan: RenderPlan, volume: Volume, textures: TextureCache, defines: Defines,
            units: dict[int, Any]) -> dict[str, Any]:
    """The brick grids the variant marches with (empty-space skipping) and their uniforms: composite
    reads the per-TF occupancy grid (per TF and segments with labels), MIP / MinIP and the isosurface the
    range grid (and with labels the grid of bricks masked whole)."""
    bricks = textures.bricks(volume)
    box = bricks.domain_box()  # MIP / MinIP: what can be skipped depends on the ray
    masked = unmasked = None
    if defines["MODE"] == MODES["composite"]:
        key, refine = plan.tf_key, None
        if plan.labels is not None:
            key, refine = _segments_grid(plan, volume, textures, bricks)
        units[BRICK_OCCUPANCY_UNIT] = bricks.occupancy_texture(key, plan.tf_table, plan.tf_opacity, refine)
        box = bricks.occupancy_box(key)
    else:
        units[BRICK_RANGE_UNIT] = bricks.range_texture
        if plan.labels is not None:
            key, make = _masks_grid(plan, volume, textures, bricks)
            units[BRICK_MASKED_UNIT], masked, unmasked = bricks.masked_texture(key, make)
    if defines["MODE"] == MODES["isosurface"]:  # (MIP / MinIP: the neighbours of the extreme may be masked)
        box = bricks.iso_box(plan.iso_value, masked, unmasked)
    adaptive = {}
    if defines.get("ADAPTIVE"):
        units[STEP_LEVELS_UNIT] = bricks.step_texture(plan.step_key, plan.step_levels)
        # chunks of a power of two of base samples, at most a brick of the smallest spacing long: every
        # stride (2^level, level <= the plan's largest) divides it (shaders/common/march.glsl)
        per_brick = BRICK * min(plan.domain.spacing) / plan.sample_distance
        chunk = max(1 << int(plan.step_levels.max()), 1 << math.floor(math.log2(per_brick) + 1e-9))
        adaptive = {"u_step_levels": STEP_LEVELS_UNIT, "u_chunk": chunk}
    return {
        **adaptive,
        "u_brick_masked": BRICK_MASKED_UNIT,
        "u_visible_lo": box[0],
        "u_visible_hi": box[1],
        "u_brick_occupancy": BRICK_OCCUPANCY_UNIT,
        "u_brick_range": BRICK_RANGE_UNIT,
        "u_brick_dims": tuple(float(b) for b in bricks.dims),
        "u_brick_size": float(BRICK),
        "u_skip_every": skip_every(volume, plan.sample_distance, str(defines["MODE"])),
        "u_brick_margin": bricks.margin,
    }


def _segments_grid(plan: RenderPlan, volume: Volume, textures: TextureCache, bricks):
    """The key and the maker of a composite's occupancy grid with segments (label_bricks.py): the TF's grid
    refined by which listed labels are masks and which are shown, over the label volume's label sets. The
    key covers everything the grid depends on and nothing else (colours and non-zero opacities do not
    change it), so dragging an opacity slider or the camera reuses it."""
    lab = plan.labels
    opacity = lab.looks[:, 3].astype(np.float64)
    what = repr((lab.labels, tuple(bool(a > 0) for a in opacity), lab.to_label.tobytes()))
    key = (f"{plan.tf_key}|seg:{lab.volume.id}:{lab.volume.frame}:"
           f"{hashlib.sha256(what.encode()).hexdigest()[:24]}")

    def refine(tf_grid: np.ndarray) -> np.ndarray:
        sets = textures.label_sets(lab.volume)
        reach = brick_reach(volume.dims, bricks.dims, BRICK, lab.to_label, sets)
        return label_occupancy(tf_grid, sets, reach, lab.labels, opacity)

    return key, refine


def _masks_grid(plan: RenderPlan, volume: Volume, textures: TextureCache, bricks):
    """The key and the maker of the grids of bricks a segmentation masks whole (label_bricks.label_masked)
    and of each brick's distance to a mask (label_bricks.mask_distance), and the box of what no mask hides
    (label_bricks.unmasked_box): they depend on the label volume, which listed labels are masks and the
    index map, not on the TF."""
    lab = plan.labels
    opacity = lab.looks[:, 3].astype(np.float64)
    what = repr((lab.labels, tuple(bool(a > 0) for a in opacity), lab.to_label.tobytes()))
    key = f"masks|{lab.volume.id}:{lab.volume.frame}:{hashlib.sha256(what.encode()).hexdigest()[:24]}"

    def make() -> tuple[np.ndarray, np.ndarray, tuple | None]:
        sets = textures.label_sets(lab.volume)
        reach = brick_reach(volume.dims, bricks.dims, BRICK, lab.to_label, sets)
        shape = bricks.dims[::-1]
        return (label_masked(sets, reach, lab.labels, opacity, shape),
                mask_distance(label_may_mask(sets, reach, lab.labels, opacity, shape)),
                unmasked_box(sets, lab.volume.data, volume.dims, lab.labels, opacity, lab.to_label))

    return key, make


def refine_binding(bound: Binding, plan: RenderPlan, coarse_unit: int) -> Binding:
    """The output-size pass of a refined frame (plan.refine_threshold): the coarse frame's program with
    REFINE, at the output size, reading the coarse frame (already drawn by `bound`) from `coarse_unit`."""
    out_w, out_h = plan.output_size
    defines = {**bound.defines, "REFINE": 1}
    uniforms = {**bound.uniforms, "u_resolution": (float(out_w), float(out_h)), "u_coarse": coarse_unit,
                "u_coarse_size": (float(plan.width), float(plan.height)),
                "u_refine_threshold": float(plan.refine_threshold)}
    return Binding(defines, variant_name(defines, bound.march), uniforms, bound.textures, bound.march)
