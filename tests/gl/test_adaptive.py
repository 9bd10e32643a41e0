"""`error_target` (per-brick adaptive steps, the ADAPTIVE variant): the frame stays under its target against
the converged float64 reference on a CT-like phantom, the real MRI and a smooth blob, in composite
(trapezoid, pre-integrated, shaded) and MIP; with every level 0 it is the fixed-step frame bit for bit."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from bench.adaptive import BLOB_TF, CASES, MIP_TF, MRI_TF, SIZE, calibration_volumes, reference_step
from bench.scenes import SHADING
from server.core.reference import render_reference
from server.render.plan import build_plan
from tests.gl.helpers import scene


@pytest.fixture(scope="module")
def volumes():
    return calibration_volumes()


@pytest.mark.parametrize("name,fields,targets", CASES,
                         ids=[f"{c[0]}-{c[1].get('mode', 'composite')}{'-shaded' if 'shading' in c[1] else ''}"
                              for c in CASES])
def test_the_frame_stays_under_its_error_target(gl, renderer, volumes, name, fields, targets):
    vol, cam = volumes[name]
    base = {"camera": cam, "width": SIZE, "height": SIZE, **fields}
    ref = render_reference(vol.data, vol.geometry, scene(**base), step=reference_step(vol, fields))
    for target in targets:
        plan = build_plan(scene(**base, error_target=target), vol, renderer.settings)
        assert plan.step_levels is not None
        image, _ = gl.call(lambda ctx, p=plan: renderer.render(vol, p), timeout=300)
        rmse = float(np.sqrt(np.mean((image.astype(np.float64) - ref) ** 2)))
        assert rmse <= target, (name, target, rmse, plan.sample_distance, plan.sample_distance_max)


def test_all_levels_zero_is_the_fixed_step_frame(gl, renderer, volumes):
    vol, cam = volumes["mri"]
    for fields in ({"transfer_function": MRI_TF}, {"transfer_function": MIP_TF, "mode": "mip"},
                   {"transfer_function": MRI_TF, "shading": SHADING}):
        fixed = build_plan(scene(camera=cam, width=24, height=24, **fields), vol, renderer.settings)
        adaptive = build_plan(scene(camera=cam, width=24, height=24, error_target=1e-3, **fields), vol,
                              renderer.settings)
        zero = dataclasses.replace(adaptive, sample_distance=fixed.sample_distance,
                                   step_levels=np.zeros_like(adaptive.step_levels), step_key="zero-levels")
        a = gl.call(lambda ctx, p=fixed: renderer.draw(vol, p))
        b = gl.call(lambda ctx, p=zero: renderer.draw(vol, p))
        assert b.variant == a.variant + "/adaptive"
        np.testing.assert_array_equal(a.image, b.image)


def test_coarser_levels_take_fewer_samples_and_change_the_frame_only_a_little(gl, renderer, volumes):
    vol, cam = volumes["blob"]
    fixed = build_plan(scene(camera=cam, width=24, height=24, transfer_function=BLOB_TF), vol, renderer.settings)
    adaptive = build_plan(scene(camera=cam, width=24, height=24, transfer_function=BLOB_TF, error_target=1e-3),
                          vol, renderer.settings)
    one = dataclasses.replace(adaptive, sample_distance=fixed.sample_distance,
                              step_levels=np.ones_like(adaptive.step_levels), step_key="one-levels")
    double = dataclasses.replace(fixed, sample_distance=2 * fixed.sample_distance)
    a = gl.call(lambda ctx: renderer.render(vol, one))[0]
    b = gl.call(lambda ctx: renderer.render(vol, double))[0]
    # every level 1: the samples of the doubled step (the jitter is a fraction of the base step instead)
    assert float(np.abs(a - b).max()) < 2e-2
    assert float(np.sqrt(np.mean((a - b) ** 2))) < 2e-3
