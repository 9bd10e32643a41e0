"""The driver's trilinear filter is as precise as the renderer assumes (bench/texture_filter.py measures it).

8-bit isosurfaces re-check, with exact values, the samples whose filtered value is within
ISO_FILTER_MARGIN_8BIT of the level: a filter error beyond that margin would let a surface be missed.
16-bit and float textures take the filtered value as exact.
"""

from __future__ import annotations

from bench.texture_filter import filter_errors
from server.render.binding import ISO_FILTER_MARGIN_8BIT


def test_the_filter_errors_stay_inside_what_the_renderer_assumes(gl):
    errors = gl.call(lambda ctx: filter_errors(ctx, positions=2048))
    assert errors["R8 (uint8, int8)"]["max"] < ISO_FILTER_MARGIN_8BIT
    for name in ("R16 (uint16, int16)", "R16F (corner texture)", "R32F (float32)"):
        assert errors[name]["max"] < 1e-6, name  # float32 rounding of the weights only
