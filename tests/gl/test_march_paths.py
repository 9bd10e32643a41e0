"""The compute path of the ray march (shaders/raycast.comp, VOXCAST_MARCH=compute) against the fragment
path (shaders/raycast.frag): the same scenes give the same float frames within 1e-6.

Both entry points include the same march (shaders/common/march.glsl) with the same #defines, so they may
differ only in how the pixel is named and where its colour goes; any other difference (a fragment-only
built-in in the march, a wrong pixel origin or row order, a missing uniform or barrier, an edge work group
storing past the frame) shows here. The fragment path itself is checked against the float64 reference in
the other GL tests, so agreement makes the compute path as right as it. The scenes (tests/gl/march_cases.py)
build every start-up variant, their 8-fetch twins (a GPU budget without room for the corner texture), and
the v2 switches; the test first checks that they do.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from server.render.binding import all_variants, boot_variants, variant_name
from server.render.plan import build_plan
from server.render.renderer import Renderer
from tests.gl import march_cases
from tests.gl.helpers import scene, volume

TOL = 1e-6  # max |compute - fragment| over every channel of every pixel


@pytest.fixture(scope="module")
def no_corner_renderers(gl, gl_settings):
    """A fragment and a compute renderer whose GPU budget holds no corner texture."""
    small = gl_settings.model_copy(update={"gpu_budget_bytes": march_cases.NO_CORNERS_BUDGET})
    compute = small.model_copy(update={"march": "compute"})
    pair = gl.call(lambda ctx: (Renderer(ctx, small, compile_all=False),
                                Renderer(ctx, compute, compile_all=False)), timeout=120)
    yield pair
    gl.call(lambda ctx: (pair[0].release(), pair[1].release()))


def draw_both(gl, fragment, compute, case, vols, labels):
    vol = vols[case.volume]
    plan = build_plan(case.scene, vol, fragment.settings, labels if case.labels else None)
    if case.step_level is not None:  # coarser steps in every brick, so the adaptive march really varies
        plan = dataclasses.replace(plan, step_levels=np.full_like(plan.step_levels, case.step_level),
                                   step_key=f"level-{case.step_level}")
    a = gl.call(lambda ctx: fragment.draw(vol, plan), timeout=120)
    b = gl.call(lambda ctx: compute.draw(vol, plan), timeout=120)
    return plan, a, b


@pytest.mark.parametrize("budget", ["default", "no-corners"])
def test_compute_and_fragment_paths_give_the_same_frames(gl, renderer, compute_renderer, no_corner_renderers,
                                                        budget):
    fragment, compute = (renderer, compute_renderer) if budget == "default" else no_corner_renderers
    vols, labels = march_cases.volumes(), march_cases.labels()
    drawn, failures = set(), []
    for case in march_cases.cases():
        plan, a, b = draw_both(gl, fragment, compute, case, vols, labels)
        assert b.variant == a.variant + "/compute", (case.name, a.variant, b.variant)
        assert a.image.shape == b.image.shape == (case.scene.height, case.scene.width, 4)
        # the case draws something: not a frame of background (that would compare nothing)
        background = [*case.scene.background, 0.0]
        assert np.abs(a.image - background).max() > 0.05, f"{case.name}: the frame is empty"
        err = float(np.abs(a.image.astype(np.float64) - b.image).max())
        if not err <= TOL:
            worst = np.unravel_index(np.argmax(np.abs(a.image - b.image)), a.image.shape)
            failures.append(f"{case.name} ({a.variant}): max |compute - fragment| = {err:.3g} at {worst}")
        if case.scene.quality == "interactive":  # the upscale pass ran on both
            assert plan.output_size == (case.scene.width, case.scene.height) != (plan.width, plan.height)
        drawn.add(a.variant)
    for r in (fragment, compute):
        for vol in [*vols.values(), labels]:
            r.schedule_release(vol.id)
    gl.call(lambda ctx: (fragment.release_pending(), compute.release_pending()))
    assert not failures, "\n".join(failures)
    if budget == "default":  # the 43 start-up variants minus the 8-fetch twins the budget rules out
        must = {variant_name(d) for d in boot_variants() if "GRADIENT_CORNERS" in d}
    else:
        must = {variant_name(d) for d in boot_variants() if "GRADIENT_CORNERS" not in d}
    assert must <= drawn, f"variants no case drew: {sorted(must - drawn)}"
    for switch in ("clip", "labels", "gradient-opacity", "light", "shadows", "preintegrated", "exact-values",
                   "adaptive"):
        assert any(switch in name.split("/") for name in drawn), switch


def test_compute_frames_of_every_size_cover_the_frame_exactly(gl, renderer, compute_renderer):
    """Sizes around the 8 x 8 work group: the edge groups' extra invocations store nothing, and every pixel
    of the frame is stored (a missed one would keep the previous frame's value: the frames alternate)."""
    k, j, i = np.mgrid[0:10, 0:10, 0:10]
    vols = [volume(((i + 2 * j + 3 * k) * 4).astype(np.uint8)), volume(np.full((10, 10, 10), 7, np.uint8))]
    cam = {"position": [30, -22, 20], "target": [4.5, 4.5, 4.5], "up": [0, 0, 1], "fov_deg": 30}
    tf = {"color": [[0, 1, 0.5, 0.2], [250, 0.2, 0.5, 1]], "opacity": [[0, 0.1], [250, 0.9]]}
    for w, h in ((1, 1), (7, 9), (8, 8), (9, 17), (64, 3), (31, 33)):
        for vol in vols:
            sc = scene(width=w, height=h, camera=cam, transfer_function=tf, jitter=False)
            plan = build_plan(sc, vol, renderer.settings)
            a = gl.call(lambda ctx: renderer.draw(vol, plan)).image
            b = gl.call(lambda ctx: compute_renderer.draw(vol, plan)).image
            assert np.abs(a.astype(np.float64) - b).max() <= TOL, (w, h)
    for vol in vols:
        renderer.schedule_release(vol.id)
        compute_renderer.schedule_release(vol.id)
    gl.call(lambda ctx: (renderer.release_pending(), compute_renderer.release_pending()))


def test_every_variant_a_plan_can_ask_for_compiles_as_a_compute_shader(gl, gl_settings):
    """All of binding.all_variants (the v2 combinations too, which a compute service builds after boot):
    the march holds nothing a compute stage refuses (a fragment built-in, a GLSL 3.30-only construct)."""
    settings = gl_settings.model_copy(update={"march": "compute"})

    def build(ctx):
        r = Renderer(ctx, settings, compile_all=False)
        try:
            r.programs.compile_all(all_variants())  # raises ShaderError naming shaders/<file>:<line>
            return len(r.programs)
        finally:
            r.release()

    assert gl.call(build, timeout=600) == len(all_variants())
