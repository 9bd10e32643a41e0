"""Pixels whose ray misses the volume (or, composite, every brick the TF can make visible).

The fragment path discards such a pixel (raycast.frag's MISS_EXIT, so that llvmpipe leaves the shader for
a SIMD group whose rays all miss) and the renderer clears the target to the background with alpha 0 first,
which is what the march returns for it. Both paths march only the rectangle of pixels whose rays can meet
the volume (binding._frame_rect: the fragment path scissors its draw, the compute path dispatches only
that rectangle's work groups) and leave the rest as cleared. The targets are kept from frame to frame, so
without that clear a pixel not marched would keep the previous frame: each test draws a frame that covers
every pixel first, on each path. The compute path does not discard (it stores every pixel of its
rectangle), so agreement with it within 1e-6 says the discarded pixels and the marched ones are what they
were.
"""

from __future__ import annotations

import numpy as np

from tests.gl.helpers import chord, pixel_rays, render, scene
from tests.gl.test_vs_reference import BG, CAM, blob_volume

TF = {"color": [[0, 0, 0, 1], [500, 1, 0.5, 0], [1000, 1, 1, 1]],
      "opacity": [[0, 0.4], [1000, 0.9]]}  # every value shows: a ray meeting the volume is not the background
SHARP = {**TF, "opacity": [[0, 0], [600, 0], [1000, 0.9]]}  # only the blob's core shows
FAR = {**CAM, "fov_deg": 50}  # the volume fills the middle of the frame; the corners' rays miss it
FILL = {**CAM, "fov_deg": 6}  # every ray meets the volume


def _cover(gl, renderer, vol, **kw):
    """Draws a frame (kw: its size) in which no pixel is the background, into the kept targets."""
    img = render(gl, renderer, vol, scene(camera=FILL, transfer_function=TF, background=[0.9, 0.0, 0.9],
                                          jitter=False, **kw))
    assert np.all(np.abs(img[..., :3] - BG).max(axis=-1) > 0.05), "the covering frame shows the background"


def _missed(vol, sc) -> np.ndarray:
    """Pixels whose ray misses the domain grown by half a voxel (no float rounding can make them hit)."""
    return ~chord(vol, *pixel_rays(sc), grow=0.5)[2]


def test_a_missed_pixel_is_the_background_after_a_frame_that_covered_it(gl, renderer, compute_renderer):
    vol = blob_volume()
    sc = scene(camera=FAR, transfer_function=TF, background=BG, jitter=False, width=40, height=36)
    missed = _missed(vol, sc)
    assert 100 < missed.sum() < missed.size - 100, "the frame needs rays that miss and rays that hit"
    _cover(gl, renderer, vol, width=40, height=36)
    frame = render(gl, renderer, vol, sc)
    assert np.array_equal(frame[missed], np.broadcast_to([*np.float32(BG), 0.0], (int(missed.sum()), 4)))
    _cover(gl, compute_renderer, vol, width=40, height=36)
    assert np.abs(frame - render(gl, compute_renderer, vol, sc)).max() <= 1e-6


def test_every_pixel_whose_ray_meets_the_volume_is_marched_off_centre_too(gl, renderer, compute_renderer):
    # the volume in the frame's top left corner: the rectangle both paths march is not symmetric about
    # the frame's centre, so a rectangle with its rows or columns mirrored would leave hit pixels unmarched
    vol = blob_volume()
    cam = {**FAR, "target": [14.0, 20.0, 2.0]}
    sc = scene(camera=cam, transfer_function=TF, background=BG, jitter=False, width=40, height=36)
    hit = ~_missed(vol, sc)
    rows, cols = np.nonzero(hit)
    assert rows.max() < 0.75 * sc.height and cols.max() < 0.75 * sc.width, "the volume is not off-centre"
    shown = chord(vol, *pixel_rays(sc), grow=-0.5)[2]  # rays that surely meet the volume
    for r in (renderer, compute_renderer):
        _cover(gl, r, vol, width=40, height=36)
        frame = render(gl, r, vol, sc)
        assert np.all(np.abs(frame[shown][:, :3] - BG).max(axis=-1) > 1e-3), r.march
        assert np.array_equal(frame[~hit], np.broadcast_to([*np.float32(BG), 0.0], (int((~hit).sum()), 4)))


def test_a_ray_past_every_visible_brick_is_the_background(gl, renderer, compute_renderer):
    # composite: the TF hides all but the blob's core, so many rays meet the volume but no visible brick
    vol = blob_volume()
    sc = scene(camera=FAR, transfer_function=SHARP, background=BG, jitter=False, width=40, height=36)
    _cover(gl, renderer, vol, width=40, height=36)
    frame = render(gl, renderer, vol, sc)
    background = np.all(frame == [*np.float32(BG), 0.0], axis=-1)
    assert background.sum() > _missed(vol, sc).sum() + 100, "no ray met the volume but no visible brick"
    assert not background.all()
    _cover(gl, compute_renderer, vol, width=40, height=36)
    assert np.abs(frame - render(gl, compute_renderer, vol, sc)).max() <= 1e-6


def test_a_refined_frame_keeps_the_background_where_its_rays_miss(gl, renderer):
    # error_target at a reduced resolution: the refine pass marches the pixels at the volume's edge, and
    # discards those whose ray misses
    vol = blob_volume()
    sc = scene(camera=FAR, transfer_function=TF, background=BG, jitter=False, width=40, height=36,
               sample_distance=None, error_target=1e-3, resolution_scale=0.5)
    missed = _missed(vol, sc)
    _cover(gl, renderer, vol, width=40, height=36)
    frame = render(gl, renderer, vol, sc)
    assert np.abs(frame[missed] - [*BG, 0.0]).max() <= 1e-6
    assert np.abs(frame[~missed] - [*BG, 0.0]).max() > 0.05
