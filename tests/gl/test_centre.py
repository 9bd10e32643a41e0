"""Frames centred on a corner of llvmpipe's tiles (server/render/centre.py) equal the plain
frames, bit for bit.

The ray caster draws the frame at an offset in a larger target and marches floor(gl_FragCoord) minus that
offset, so every pixel's value comes from the same arithmetic on the same pixel; a wrong offset, row order,
viewport or copy shows as a difference here. Every scene of tests/gl/march_cases.py (every start-up variant
and the v2 switches, interactive frames through the upscaler, error_target's refine pass) is drawn centred
and plainly, at sizes whose centre is not on a tile corner.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from server.render.centre import TILE, tile_origin
from server.render.plan import build_plan
from tests.gl import march_cases


def test_the_origin_puts_the_frames_centre_on_a_tile_boundary():
    for n in (1, 8, 31, 64, 96, 100, 136, 192, 256, 500, 512):
        o = tile_origin(n)
        assert 0 <= o < TILE and (o + n // 2) % TILE == 0
    assert tile_origin(512) == tile_origin(256) == tile_origin(128) == 0  # already there: drawn as before
    assert tile_origin(192) == 32 and tile_origin(96) == 16


def draw_both(gl, renderer, vol, plan):
    def both(ctx):
        try:
            renderer.centring.enabled = False
            plain = renderer.draw(vol, plan)
            renderer.centring.enabled = True
            return plain, renderer.draw(vol, plan)
        finally:
            renderer.centring.enabled = True

    return gl.call(both, timeout=120)


def test_centred_frames_equal_the_plain_ones(gl, renderer):
    assert renderer.centring.enabled, "these tests run on llvmpipe, where frames are centred on its tiles"
    vols, labels = march_cases.volumes(), march_cases.labels()
    failures = []
    for case in march_cases.cases():
        sc = dataclasses.replace(case.scene, width=100, height=72)  # origins (14, 28); interactive: 50 x 36
        vol = vols[case.volume]
        plan = build_plan(sc, vol, renderer.settings, labels if case.labels else None)
        if case.step_level is not None:
            plan = dataclasses.replace(plan, step_levels=np.full_like(plan.step_levels, case.step_level),
                                       step_key=f"level-{case.step_level}")
        assert renderer.centring.origin(plan.width, plan.height) != (0, 0)
        plain, centred = draw_both(gl, renderer, vol, plan)
        assert plain.variant == centred.variant
        if not np.array_equal(plain.image, centred.image):
            diff = np.abs(plain.image - centred.image)
            failures.append(f"{case.name} ({plain.variant}): max |diff| {diff.max():.3g}")
    assert not failures, "\n".join(failures)


@pytest.mark.parametrize("size", [(192, 192), (96, 96), (64, 64), (8, 8), (200, 130), (512, 512)])
def test_centred_frames_of_other_sizes_too(gl, renderer, size):
    vols = march_cases.volumes()
    case = march_cases.cases()[0]
    plan = build_plan(dataclasses.replace(case.scene, width=size[0], height=size[1]), vols[case.volume],
                      renderer.settings)
    plain, centred = draw_both(gl, renderer, vols[case.volume], plan)
    np.testing.assert_array_equal(plain.image, centred.image)
    assert np.any(plain.image[..., 3] > 0)  # the blob is in the frame
