"""`error_target` (per-brick adaptive steps, the ADAPTIVE variant): the frame stays under its target against
the converged float64 reference on a CT-like phantom, the real MRI and a smooth blob, in composite
(trapezoid, pre-integrated, shaded) and MIP; with every level 0 it is the fixed-step frame bit for bit."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from bench.adaptive import BLOB_TF, CASES, CT_TF, MIP_TF, MRI_TF, SIZE, calibration_volumes, reference_step
from bench.scenes import SHADING
from server.core.reference import render_reference
from server.render.plan import build_plan
from tests.gl.helpers import scene


@pytest.fixture(scope="module")
def volumes():
    return calibration_volumes()


@pytest.mark.parametrize("name,fields,targets", CASES,
                         ids=[f"{c[0]}-{c[1].get('mode', 'composite')}"
                              f"{'-shaded' if 'shading' in c[1] else ''}" for c in CASES])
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
    fixed = build_plan(scene(camera=cam, width=24, height=24, transfer_function=BLOB_TF), vol,
                       renderer.settings)
    adaptive = build_plan(scene(camera=cam, width=24, height=24, transfer_function=BLOB_TF,
                                error_target=1e-3),
                          vol, renderer.settings)
    one = dataclasses.replace(adaptive, sample_distance=fixed.sample_distance,
                              step_levels=np.ones_like(adaptive.step_levels), step_key="one-levels")
    double = dataclasses.replace(fixed, sample_distance=2 * fixed.sample_distance)
    a = gl.call(lambda ctx: renderer.render(vol, one))[0]
    b = gl.call(lambda ctx: renderer.render(vol, double))[0]
    # every level 1: the samples of the doubled step (the jitter is a fraction of the base step instead)
    assert float(np.abs(a - b).max()) < 2e-2
    assert float(np.sqrt(np.mean((a - b) ** 2))) < 2e-3


REFINED = [("ct", {"transfer_function": CT_TF}), ("mri", {"transfer_function": MRI_TF}),
           ("ct", {"transfer_function": MIP_TF, "mode": "mip"})]


@pytest.mark.parametrize("name,fields", REFINED,
                         ids=[f"{c[0]}-{c[1].get('mode', 'composite')}" for c in REFINED])
def test_refined_reduced_resolution_frames_stay_under_the_target(gl, renderer, volumes, name, fields):
    """error_target with fewer rays than pixels: the output-size pass marches where the coarse frame is
    not smooth (REFINE), so the target holds where the plain upscale is far over it."""
    vol, cam = volumes[name]
    base = {"camera": cam, "width": SIZE, "height": SIZE, **fields}
    ref = render_reference(vol.data, vol.geometry, scene(**base), step=reference_step(vol, fields))
    for target in (1e-2, 3e-3):
        for scale in (0.5, 0.25):
            plan = build_plan(scene(**base, error_target=target, resolution_scale=scale), vol,
                              renderer.settings)
            assert plan.refine_threshold is not None and plan.output_size == (SIZE, SIZE)
            frame = gl.call(lambda ctx, p=plan: renderer.draw(vol, p), timeout=300)
            assert frame.variant.endswith("/adaptive/refined") and frame.image.shape == (SIZE, SIZE, 4)
            rmse = float(np.sqrt(np.mean((frame.image.astype(np.float64) - ref) ** 2)))
            assert rmse <= target, (name, target, scale, rmse)
            plain = dataclasses.replace(plan, refine_threshold=None)  # the uniform upscale of the same rays
            up = gl.call(lambda ctx, p=plain: renderer.draw(vol, p), timeout=300).image
            assert float(np.sqrt(np.mean((up.astype(np.float64) - ref) ** 2))) > rmse


def test_the_refine_threshold_moves_between_the_upscale_and_the_full_frame(gl, renderer, volumes):
    vol, cam = volumes["ct"]
    plan = build_plan(scene(camera=cam, width=SIZE, height=SIZE, transfer_function=CT_TF, error_target=3e-3,
                            resolution_scale=0.5), vol, renderer.settings)
    full = dataclasses.replace(plan, width=SIZE, height=SIZE, output_size=None, refine_threshold=None)
    draws = {t: gl.call(lambda ctx, p=dataclasses.replace(plan, refine_threshold=t): renderer.draw(vol, p))
                .image
             for t in (0.0, 1e9)}
    upscaled = gl.call(lambda ctx: renderer.draw(vol, dataclasses.replace(plan, refine_threshold=None))).image
    every = gl.call(lambda ctx: renderer.draw(vol, full)).image
    np.testing.assert_allclose(draws[1e9], upscaled, atol=1e-6)  # nothing marches: the bilinear upscale
    marched = np.any(draws[0.0] != upscaled, axis=-1)
    assert marched.mean() > 0.1  # threshold 0: every pixel whose coarse texels differ marches its own ray
    np.testing.assert_array_equal(draws[0.0][marched], every[marched])
