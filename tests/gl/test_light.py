"""The GL renderer's v2 directional light (`light`, LIGHT define) against closed forms and the reference."""

from __future__ import annotations

import numpy as np
import pytest

from server.core.reference import render_reference
from server.render.binding import plan_variant, variant_name
from server.render.plan import build_plan
from tests.gl.helpers import render, scene, volume
from tests.gl.test_vs_reference import BG, CAM, TF, D, blob_volume, compare, compare_iso
from tests.unit.test_light import DIRECTIONS, body, closed_form, linear_field


def linear_volume():
    data, g = linear_field()
    return volume(data.astype(np.float32), spacing=g.spacing, origin=g.origin, direction=g.direction)


@pytest.mark.parametrize("direction", DIRECTIONS)
@pytest.mark.parametrize("mode", ["composite", "isosurface"])
def test_directional_light_on_a_linear_field_is_the_closed_form(gl, renderer, direction, mode):
    vol = linear_volume()
    extra = {"mode": "isosurface", "iso_value": 105.0} if mode == "isosurface" else {}
    sc = scene(**body(direction, **extra), sample_distance=0.2, preintegration=False)
    plan = build_plan(sc, vol, renderer.settings)
    assert "light" in variant_name(plan_variant(plan))
    img = render(gl, renderer, vol, sc)
    lit = img[..., 3] > 0.05
    assert lit.sum() > 30
    got = img[lit][:, :3] / img[lit][:, 3:]
    want = closed_form(direction)
    # float32 gradient and normalisation; the specular power amplifies |N.H| rounding by p = 9
    assert np.abs(got - want).max() <= 2e-4, f"max {np.abs(got - want).max():.3g}: {got[0]} vs {want}"


def test_a_scene_without_light_runs_the_headlight_program_with_the_same_bytes(gl, renderer):
    vol = blob_volume()
    kw = dict(width=24, height=20, camera=CAM, transfer_function=TF, sample_distance=D, background=BG,
              shading={"ambient": 0.1, "diffuse": 0.7, "specular": 0.5, "shininess": 16})
    plain, null = scene(**kw), scene(**kw, light=None)
    name = variant_name(plan_variant(build_plan(plain, vol, renderer.settings)))
    assert "light" not in name
    assert name == variant_name(plan_variant(build_plan(null, vol, renderer.settings)))
    np.testing.assert_array_equal(render(gl, renderer, vol, plain), render(gl, renderer, vol, null))


@pytest.mark.parametrize("mode", ["mip", "average"])
def test_light_makes_no_new_program_where_nothing_is_shaded(gl, renderer, mode):
    vol = blob_volume()
    kw = dict(width=16, height=12, camera=CAM, transfer_function=TF, sample_distance=D, mode=mode,
              shading={})
    plain, lit = scene(**kw), scene(**kw, light={"direction": [1, 2, -0.5]})
    assert plan_variant(build_plan(plain, vol, renderer.settings)) == plan_variant(
        build_plan(lit, vol, renderer.settings))
    np.testing.assert_array_equal(render(gl, renderer, vol, plain), render(gl, renderer, vol, lit))


@pytest.mark.parametrize("preintegration", [False, True])
def test_composite_with_a_light_on_a_curved_field_matches_the_reference(gl, renderer, preintegration):
    vol = blob_volume()
    sc = scene(width=24, height=20, camera=CAM, transfer_function=TF, sample_distance=D, background=BG,
               shading={"ambient": 0.1, "diffuse": 0.7, "specular": 0.5, "shininess": 16},
               light={"direction": [-0.3, 1.0, -0.6]}, preintegration=preintegration)
    img, ref = compare(gl, renderer, vol, sc, 3e-3, what="lit blob")
    head = render_reference(vol.data, vol.geometry, scene(**{**sc_kw(sc), "light": None}), step=D / 4)
    assert np.abs(ref - head).max() > 0.02  # the light is seen


def sc_kw(sc):
    return dict(width=sc.width, height=sc.height, camera=CAM, transfer_function=TF, sample_distance=D,
                background=BG, shading={"ambient": 0.1, "diffuse": 0.7, "specular": 0.5, "shininess": 16})


def test_isosurface_with_a_light_on_a_curved_field_matches_the_reference(gl, renderer):
    vol = blob_volume()
    near = {"position": [30, 28, 22], "target": [9.5, 14.25, 7.6], "up": [0, 0, 1], "fov_deg": 40}
    sc = scene(width=24, height=20, camera=near, transfer_function=TF, sample_distance=D, background=BG,
               mode="isosurface", iso_value=400.0, shading={"specular": 0.6, "shininess": 24},
               light={"direction": [0.2, -1.0, -0.4]})
    compare_iso(gl, renderer, vol, sc, tol=1e-4)
