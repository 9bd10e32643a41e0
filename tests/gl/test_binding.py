"""The binding (server/render/binding.py): the one place that picks a plan's program and feeds it. Every
uniform a variant's program reads gets a value and every sampler it reads a bound texture unit, for every
mode, model, shading and data type, on both marches (fragment and compute); the variant's name is unique
and is what the frame reports."""

from __future__ import annotations

import moderngl
import numpy as np
import pytest

from server.render.binding import (
    BRICK_OCCUPANCY_UNIT,
    BRICK_RANGE_UNIT,
    CORNERS_UNIT,
    FRAME_IMAGE_UNIT,
    PREINT_UNIT,
    STEP_LEVELS_UNIT,
    TF_UNIT,
    VOLUME_UNIT,
    all_variants,
    bind,
    variant_name,
)
from server.render.plan import build_plan
from tests.gl.helpers import scene, volume

SAMPLER_UNITS = {"u_volume": VOLUME_UNIT, "u_tf": TF_UNIT, "u_pieces": PREINT_UNIT, "u_corners": CORNERS_UNIT,
                 "u_brick_occupancy": BRICK_OCCUPANCY_UNIT, "u_brick_range": BRICK_RANGE_UNIT,
                 "u_step_levels": STEP_LEVELS_UNIT}
CAM = {"position": [30, -22, 20], "target": [5.5, 4.5, 3.5], "up": [0, 0, 1], "fov_deg": 40}
TF = {"color": [[0, 0.9, 0.4, 0.1], [200, 0.2, 0.6, 1.0]], "opacity": [[0, 0], [60, 0.05], [200, 0.6]]}
SHARP = {"color": [[0, 1, 1, 1]], "opacity": [[0, 0], [100, 0], [100, 0.5]]}

SCENES = [
    dict(mode="composite"),
    dict(mode="composite", shading={}),
    dict(mode="composite", shading={}, transfer_function=SHARP),  # pre-integrated
    dict(mode="composite", volume_model="emission", interpolation="nearest", shading={}),
    dict(mode="composite", volume_model="absorption", shading={}),
    dict(mode="mip"),
    dict(mode="minip", interpolation="nearest"),
    dict(mode="average"),
    dict(mode="isosurface", iso_value=90.0),
    dict(mode="isosurface", iso_value=90.0, shading={}),
    dict(mode="isosurface", iso_value=90.0, crop={"min": [1, 1, 1], "max": [9, 8, 6]},
         clip_planes=[{"point": [5, 5, 4], "normal": [1, 1, 0]}]),
    dict(mode="composite", shading={}, clip_planes=[{"point": [5, 5, 4], "normal": [1, 1, 0]}]),
    dict(mode="composite", gradient_opacity=[[0, 0], [30, 1]]),
    dict(mode="composite", shading={}, gradient_opacity=[[0, 0], [30, 1]], volume_model="emission"),
    dict(mode="composite", shading={}, light={"direction": [1, -2, 0.5]}),
    dict(mode="composite", shading={}, transfer_function=SHARP, light={"direction": [1, -2, 0.5]}),
    dict(mode="isosurface", iso_value=90.0, shading={}, light={"direction": [0, 0, -1]}),
    dict(mode="composite", shading={}, gradient_opacity=[[0, 0], [30, 1]],
         light={"direction": [1, -2, 0.5], "shadows": True}),
    dict(mode="composite", shading={}, transfer_function=SHARP,
         light={"direction": [1, -2, 0.5], "shadows": True},
         clip_planes=[{"point": [5, 5, 4], "normal": [1, 1, 0]}]),
    dict(mode="isosurface", iso_value=90.0, shading={}, light={"direction": [0, 0, -1], "shadows": True},
         crop={"min": [1, 1, 1], "max": [9, 8, 6]}),
    dict(mode="composite", error_target=1e-3),  # per-brick steps (ADAPTIVE)
    dict(mode="composite", shading={}, transfer_function=SHARP, error_target=1e-3),
    dict(mode="mip", error_target=1e-3, clip_planes=[{"point": [5, 5, 4], "normal": [1, 1, 0]}]),
]


def data(dtype) -> np.ndarray:
    k, j, i = np.mgrid[0:8, 0:10, 0:12].astype(np.float64)
    return (100 + 90 * np.sin(0.6 * i) * np.cos(0.4 * j + 0.3 * k)).astype(dtype)


@pytest.mark.parametrize("march", ["fragment", "compute"])
@pytest.mark.parametrize("dtype", [np.uint8, np.float32])
@pytest.mark.parametrize("kw", SCENES,
                         ids=lambda kw: "-".join(f"{k}={v}" for k, v in kw.items()
                                                 if k != "transfer_function"))
def test_every_uniform_and_sampler_the_program_reads_is_bound(gl, request, dtype, kw, march):
    renderer = request.getfixturevalue("renderer" if march == "fragment" else "compute_renderer")
    vol = volume(data(dtype))
    sc = scene(width=16, height=12, camera=CAM, **{"transfer_function": TF, **kw})
    plan = build_plan(sc, vol, renderer.settings)

    def check(ctx):
        bound = bind(plan, vol, renderer.textures, renderer._table_texture, renderer.march)
        prog = renderer.programs.get(bound.defines).program
        uniforms = {name for name in prog if isinstance(prog[name], moderngl.Uniform)}
        return bound, uniforms

    bound, uniforms = gl.call(check)
    assert uniforms, "no active uniform: the check would be empty"
    assert uniforms <= set(bound.uniforms), f"{bound.name}: no value for {uniforms - set(bound.uniforms)}"
    for sampler in uniforms & set(SAMPLER_UNITS):
        assert bound.uniforms[sampler] == SAMPLER_UNITS[sampler]
        assert SAMPLER_UNITS[sampler] in bound.textures, f"{bound.name}: nothing bound for {sampler}"
    assert bound.name.split("/")[0] == sc.mode
    assert bound.march == march and (bound.name.endswith("/compute") == (march == "compute"))
    if march == "compute":
        assert "u_frame" in uniforms and bound.uniforms["u_frame"] == FRAME_IMAGE_UNIT
    assert ("adaptive" in bound.name.split("/")) == (sc.error_target is not None)
    frame = gl.call(lambda ctx: renderer.draw(vol, plan))
    assert frame.variant == bound.name
    renderer.schedule_release(vol.id)
    gl.call(lambda ctx: renderer.release_pending())


def test_the_corner_texture_is_chosen_by_the_binding_when_it_fits(gl, renderer):
    vol = volume(data(np.uint8))
    plan = build_plan(scene(width=16, height=12, camera=CAM, transfer_function=TF, shading={}), vol,
                      renderer.settings)
    frame = gl.call(lambda ctx: renderer.draw(vol, plan))
    assert frame.variant == "composite/emission_absorption/linear/shaded/corners"
    renderer.schedule_release(vol.id)
    gl.call(lambda ctx: renderer.release_pending())


def test_variant_names_are_unique():
    names = [variant_name(d) for d in all_variants()]
    assert len(set(names)) == len(names) == 784  # every variant a plan can ask for (binding.all_variants)
    assert "mip/linear" in names and "isosurface/linear/shaded/exact-values" in names
