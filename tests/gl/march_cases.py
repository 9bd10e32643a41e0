"""Scenes that together build every start-up program variant of the ray march and every v2 switch, for
tests that compare two ways of running the same march (the fragment and the compute path,
tests/gl/test_march_paths.py).

Every mode, composite's three models, both interpolations, shaded and not, pre-integrated or not, 8-bit
data (exact values, the corner texture) and float data, then the v2 switches (clip, labels with colours
and masks, gradient opacity, a directional light, shadows (rays, and the light volume), error_target's
per-brick steps), several rays per pixel, jitter, and interactive frames at a reduced resolution scale
(the upscale pass). Small frames: the point is coverage, not pixels.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from server.core.scene import Scene
from server.volumes.model import Volume
from tests.gl.helpers import scene, volume
from tests.gl.test_labels import label_volume, segs
from tests.gl.test_vs_reference import BG, CAM, NEAR_CAM, TF, blob

D = 0.25  # world; the blob's spacing is >= 0.8, so ~1/4 voxel
U8 = 255 / 1000  # the 8-bit blob's values are the float blob's times this


@dataclass(frozen=True)
class MarchCase:
    name: str
    volume: str  # "f32" | "u8": the blob at that precision
    scene: Scene
    labels: bool = False  # draw with label_volume()
    step_level: int | None = None  # ADAPTIVE: every brick's step level forced to this (coarser steps)


def volumes() -> dict[str, Volume]:
    b = blob()
    return {"f32": volume(b, spacing=(1.0, 1.5, 0.8)),
            "u8": volume(np.round(b * U8).astype(np.uint8), spacing=(1.0, 1.5, 0.8))}


def labels() -> Volume:
    return label_volume()


def _tf(dtype: str, opacity=TF["opacity"]) -> dict:
    s = 1.0 if dtype == "f32" else U8
    return {"color": [[v * s, *c] for v, *c in TF["color"]], "opacity": [[v * s, a] for v, a in opacity]}


OPAQUE = [[0, 0.8], [1000, 1.0]]  # MIP / MinIP / average: even the smallest values show


def _base(dtype: str, **kw) -> Scene:
    kw.setdefault("camera", CAM)
    kw = {"width": 24, "height": 20, "transfer_function": _tf(dtype), "sample_distance": D, "background": BG,
          "jitter": False, **kw}
    return scene(**kw)


def cases() -> list[MarchCase]:
    out: list[MarchCase] = []
    models = ("emission_absorption", "emission", "absorption")
    for dtype, model, interp, shaded, pre in itertools.product(
            ("f32", "u8"), models, ("linear", "nearest"), (False, True), (False, True)):
        look = ("shaded" if shaded else "flat") + ("-preint" if pre else "")
        out.append(MarchCase(f"composite-{dtype}-{model}-{interp}-{look}", dtype,
                             _base(dtype, volume_model=model, interpolation=interp,
                                   shading={} if shaded else None, preintegration=pre)))
    for dtype, interp, shaded in itertools.product(("f32", "u8"), ("linear", "nearest"), (False, True)):
        level = 400 * (1 if dtype == "f32" else U8)
        out.append(MarchCase(f"isosurface-{dtype}-{interp}-{'shaded' if shaded else 'flat'}", dtype,
                             _base(dtype, mode="isosurface", camera=NEAR_CAM, iso_value=level,
                                   interpolation=interp, shading={} if shaded else None)))
    opaque = _tf("f32", OPAQUE)
    for mode, interp in itertools.product(("mip", "minip", "average"), ("linear", "nearest")):
        out.append(MarchCase(f"{mode}-f32-{interp}", "f32",
                             _base("f32", mode=mode, interpolation=interp, transfer_function=opaque)))
    planes = [{"point": [9.5, 14.25, 7.6], "normal": [0.3, 1.0, 0.2]}]
    crop = {"min": [2, 3, 1], "max": [17, 16, 18]}
    shadow = {"direction": [-1, 0.2, -0.3], "shadows": True}
    f32, u8 = (lambda **kw: _base("f32", **kw)), (lambda **kw: _base("u8", **kw))
    out += [
        MarchCase("clip-composite-shaded", "f32", f32(shading={}, crop=crop, clip_planes=planes)),
        MarchCase("clip-mip", "f32", f32(mode="mip", clip_planes=planes, transfer_function=opaque)),
        MarchCase("clip-isosurface", "f32", f32(mode="isosurface", camera=NEAR_CAM, iso_value=400, shading={},
                                                crop=crop)),
        MarchCase("labels-composite", "f32",
                  f32(shading={}, labels=segs((1, [1, 0, 0], 0.5), (2, [0, 1, 0], 0.2))), True),
        MarchCase("labels-mask-mip", "f32",
                  f32(mode="mip", labels=segs((1, [0, 0, 0], 0)), transfer_function=opaque), True),
        MarchCase("gradient-opacity", "f32",
                  f32(shading={}, gradient_opacity=[[0, 0], [150, 0.2], [400, 1]])),
        MarchCase("gradient-opacity-preint", "u8",
                  u8(gradient_opacity=[[0, 0], [40, 1]], preintegration=True)),
        MarchCase("light", "f32", f32(shading={}, light={"direction": [1, 2, -0.5]})),
        MarchCase("light-shadows", "f32", f32(shading={}, light=shadow)),
        MarchCase("light-volume-clip", "f32", f32(shading={}, light=shadow, shadow_method="volume",
                                                  clip_planes=planes)),
        MarchCase("light-shadows-isosurface", "u8",
                  u8(mode="isosurface", camera=NEAR_CAM, iso_value=100, shading={},
                     light={"direction": [0, 0, -1], "shadows": True})),
        MarchCase("spp4-jitter", "f32", f32(shading={}, samples_per_pixel=4, jitter=True)),
        MarchCase("jitter-preint", "u8", u8(preintegration=True, jitter=True)),
        MarchCase("spp9-mip", "f32", f32(mode="mip", samples_per_pixel=9, transfer_function=opaque)),
        MarchCase("interactive", "f32",
                  f32(width=51, height=40, shading={}, quality="interactive", sample_distance=None)),
        MarchCase("interactive-scale", "u8",
                  u8(width=45, height=33, quality="interactive", resolution_scale=0.3, sample_distance=None)),
        MarchCase("odd-size", "f32", f32(width=13, height=7, shading={})),  # not a work-group multiple
        MarchCase("adaptive", "f32", f32(shading={}, sample_distance=None, error_target=1e-3)),
        MarchCase("adaptive-levels", "u8", u8(sample_distance=None, error_target=1e-3, jitter=True),
                  step_level=1),
        MarchCase("adaptive-mip-levels", "f32",
                  f32(mode="mip", sample_distance=None, error_target=1e-3, transfer_function=opaque),
                  step_level=2),
    ]
    return out


# A GPU budget that holds both blobs, their brick grids and the label volume but not a corner texture
# (4x the volume's bytes): the renderer then runs the 8-fetch gradient twins of the corner variants.
NO_CORNERS_BUDGET = 60_000
