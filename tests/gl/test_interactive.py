"""The interactive frame (`quality: "interactive"`): fewer rays, a coarser step, the same program and the
same GPU memory as the still frame, upscaled to the asked size."""

from __future__ import annotations

import numpy as np
import pytest

from server.render.binding import plan_variant
from server.render.plan import EARLY_TERMINATION, INTERACTIVE_TERMINATION, build_plan
from tests.gl.helpers import scene, volume

N = 20
CAM = {"position": [45, -35, 30], "target": [9.5, 9.5, 9.5], "up": [0, 0, 1], "fov_deg": 40}
TF = {"color": [[0, 0.9, 0.6, 0.3], [100, 0.3, 0.7, 1.0]], "opacity": [[0, 0], [30, 0.3], [100, 0.8]]}


def test_interactive_frame_full_size_close_to_still_and_no_extra_memory(gl, renderer):
    k, j, i = (np.mgrid[0:N, 0:N, 0:N] - 9.5) / 9.5
    vol = volume((100 * np.exp(-2.5 * (i**2 + j**2 + k**2))).astype(np.float32))
    base = dict(width=51, height=40, camera=CAM, transfer_function=TF, shading={})
    still_plan = build_plan(scene(**base), vol, renderer.settings)
    same = build_plan(scene(**base, quality="still"), vol, renderer.settings)
    assert (same.width, same.height, same.output_size) == (51, 40, None)
    assert plan_variant(same) == plan_variant(still_plan)
    inter = build_plan(scene(**base, quality="interactive"), vol, renderer.settings)
    assert (inter.width, inter.height, inter.output_size) == (26, 20, (51, 40))
    assert plan_variant(inter) == plan_variant(still_plan)
    assert inter.sample_distance == 2 * still_plan.sample_distance
    # early termination: looser for the interactive frame; where an error target chooses the steps, a
    # tenth of the target between the two; where it does not (a given step), the quality's
    assert (EARLY_TERMINATION, INTERACTIVE_TERMINATION) == (1e-4, 1e-3)
    assert (still_plan.termination, inter.termination) == (EARLY_TERMINATION, INTERACTIVE_TERMINATION)
    cases = (("interactive", 1e-3, None, 1e-4), ("still", 3e-3, None, 3e-4), ("still", 3e-2, None, 1e-3),
             ("interactive", 1e-4, None, 1e-4), ("interactive", 1e-3, 0.5, 1e-3), ("still", 3e-2, 0.5, 1e-4))
    for quality, target, given, termination in cases:
        targeted = build_plan(scene(**base, quality=quality, sample_distance=given, error_target=target), vol,
                              renderer.settings)
        assert (targeted.step_levels is not None) is (given is None)
        assert targeted.termination == pytest.approx(termination), (quality, target, given)

    before = gl.call(lambda ctx: renderer.textures.bytes_used)
    still, _ = gl.call(lambda ctx: renderer.render(vol, still_plan))
    with_grid = gl.call(lambda ctx: renderer.textures.bytes_used)
    fast, _ = gl.call(lambda ctx: renderer.render(vol, inter))
    assert fast.shape == still.shape == (40, 51, 4)
    assert gl.call(lambda ctx: renderer.textures.bytes_used) == with_grid  # the still frame's textures
    rmse = np.sqrt(np.mean((fast[..., :3].astype(np.float64) - still[..., :3]) ** 2))
    assert 1e-5 < rmse < 0.05, rmse
    renderer.schedule_release(vol.id)
    gl.call(lambda ctx: renderer.release_pending())
    assert gl.call(lambda ctx: renderer.textures.bytes_used) == before
