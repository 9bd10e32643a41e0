"""The plan's per-TF tables are made once per (TF, data range) and shared: a drag repeats its TF."""

from __future__ import annotations

import numpy as np
import pytest

from server.api.schemas import Scene
from server.config import Settings
from server.core.preintegration import tf_pieces
from server.core.transfer import build_table, evaluate
from server.render.plan import build_plan
from server.volumes.model import Geometry, Volume

CAM = {"position": [20, 20, 20], "target": [2.5, 2, 1.5], "up": [0, 0, 1]}
SHARP = {"color": [[0, 1, 0.5, 0.25], [200, 0.2, 0.4, 1]], "opacity": [[0, 0], [100, 0], [100, 0.5]]}


def plan_of(vol, settings, **kw):
    body = {"camera": CAM, "width": 8, "height": 8, "transfer_function": SHARP, **kw}
    return build_plan(Scene.model_validate(body).to_core(), vol, settings)


def test_same_tf_shares_tables_and_a_change_makes_new_ones(tmp_path):
    vol = Volume("v1", "v", np.arange(4 * 5 * 6, dtype=np.uint8).reshape(4, 5, 6) * 2, Geometry())
    settings = Settings(data_dir=tmp_path, demo_volume=False)
    a = plan_of(vol, settings)
    b = plan_of(vol, settings, camera={**CAM, "position": [25, 18, 20]})  # a drag: only the camera moves
    assert a.tf_table is b.tf_table and a.preint_pieces is b.preint_pieces and a.tf_key == b.tf_key
    # what is shared is what building it anew gives
    fresh = build_table(SHARP["color"], SHARP["opacity"], vol.value_range, integer_data=True)
    np.testing.assert_array_equal(a.tf_table.rgba, fresh.rgba)
    np.testing.assert_array_equal(a.preint_pieces.rgba_lo,
                                  tf_pieces(SHARP["color"], SHARP["opacity"]).rgba_lo)
    with pytest.raises(ValueError):  # shared between plans: nobody may write into it
        a.tf_table.rgba[0, 0] = 1.0

    moved = {**SHARP, "opacity": [[0, 0], [120, 0], [120, 0.5]]}
    c = plan_of(vol, settings, transfer_function=moved)
    assert c.tf_key != a.tf_key and not np.array_equal(c.tf_table.rgba, a.tf_table.rgba)
    # the same TF over another data range is another table
    other = Volume("v2", "v", np.arange(4 * 5 * 6, dtype=np.uint8).reshape(4, 5, 6), Geometry())
    assert plan_of(other, settings).tf_key != a.tf_key


def test_iso_colour_is_the_tf_at_the_level(tmp_path):
    vol = Volume("v1", "v", np.arange(4 * 5 * 6, dtype=np.uint8).reshape(4, 5, 6) * 2, Geometry())
    settings = Settings(data_dir=tmp_path, demo_volume=False)
    for level in (50.0, 150.0, 50.0):
        p = plan_of(vol, settings, mode="isosurface", iso_value=level)
        want = evaluate(SHARP["color"], SHARP["opacity"], [level])[0, :3]
        np.testing.assert_allclose(p.iso_color, want, rtol=0, atol=0)
