"""The light-transmittance volume (`shadow_method: "volume"`, server/render/light_volume.py): the shadowed
composites of tests/gl/test_shadows.py rendered through it, against the same float64 references and
targets, its cache key (everything the extinction depends on, never the camera), and its limit."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import tests.gl.test_shadows as shadow_tests
from bench.shadow_scenes import BLOB_CAM, LIGHTS, SMOOTH_TF, two_blobs
from server.render.plan import LIGHT_VOLUME_FACTOR, build_plan
from tests.gl import helpers
from tests.gl.helpers import render, scene, volume
from tests.unit.test_shadows import CAM, H_COS, SHADING, SIGMA, pixel_x, ramp, shaded


@pytest.fixture
def through_the_volume(monkeypatch, renderer):
    """test_shadows' scenes with shadow_method "volume"; yields a check that the volume was used."""
    monkeypatch.setattr(shadow_tests, "scene", lambda **kw: helpers.scene(shadow_method="volume", **kw))
    before = renderer.light_volumes.builds
    yield
    assert renderer.light_volumes.builds > before  # the frames read a light volume (none fell back to rays)


@pytest.mark.parametrize("light", LIGHTS.values(), ids=LIGHTS.keys())
def test_the_hard_lights_meet_the_targets_through_the_volume(gl, renderer, through_the_volume, light):
    """Parallel to a face, from behind the camera, towards it, grazing an edge, oblique: RMSE <= 4e-3, max
    <= 2e-2 against the reference at the default quality (and at a coarser explicit step no worse than
    the unshadowed frame), as the shadow rays."""
    shadow_tests.test_shadows_match_the_reference(gl, renderer, light, "composite")


def test_an_opaque_occluder_through_the_volume(gl, renderer, through_the_volume):
    """The hard shadow of an opaque plate: the targets hold farther than a voxel from its edges."""
    shadow_tests.test_an_opaque_occluder_casts_a_hard_shadow_farther_than_a_voxel_from_its_edge(gl, renderer)


def test_a_clip_plane_clips_the_light_volume(gl, renderer, through_the_volume):
    shadow_tests.test_a_clip_plane_removes_the_occluder_from_the_light_path(gl, renderer)


def test_a_crop_clips_the_light_volume(gl, renderer, through_the_volume):
    shadow_tests.test_a_crop_removes_the_occluder_from_the_light_path(gl, renderer)


def test_a_masked_segment_casts_no_shadow_through_the_volume(gl, renderer, through_the_volume):
    shadow_tests.test_segments_enter_the_shadow_extinction(gl, renderer, (1, [0, 0, 0], 0.0), False)


def test_a_shown_segment_casts_its_own_shadow_through_the_volume(gl, renderer):
    """A shown segment's extinction jumps at its label faces (nearest label), so its shadow has a hard
    edge that the interpolated volume blurs over a texel: measured RMSE 9.0e-3, max 0.14 against the
    reference (the shadow rays: within 5e-3 / 4e-2, test_shadows.py); the volume is not within the
    targets here (docs/accuracy.md). What holds: the shadow is the segment's (stronger than the TF's)."""
    vol, labels = volume(two_blobs()), shadow_tests.upper_labels()
    segs = {"volume_id": labels.id, "segments": [{"label": 1, "color": [0.2, 0.4, 1.0], "opacity": 0.5}]}
    kw = dict(**shadow_tests.BLOB_KW, labels=segs, sample_distance=0.1)
    sc = scene(**kw, light=shadow_tests.ABOVE, shadow_method="volume")
    img = shadow_tests.draw(gl, renderer, vol, sc, labels)
    assert variant_of(renderer, vol, sc, labels).endswith("/light-volume")
    ref = shadow_tests.render_reference(vol.data, vol.geometry, sc, step=0.05,
                                        labels=(labels.data, labels.geometry))
    rmse, worst = shadow_tests.errors(img, ref)
    assert rmse <= 1e-2 and worst <= 0.15, (rmse, worst)
    plain = scene(**kw, light={"direction": shadow_tests.ABOVE["direction"]})
    term = img - shadow_tests.draw(gl, renderer, vol, plain, labels)
    tf_term = (render(gl, renderer, vol, scene(**shadow_tests.BLOB_KW, light=shadow_tests.ABOVE,
                                               shadow_method="volume"))
               - render(gl, renderer, vol, scene(**shadow_tests.BLOB_KW, sample_distance=0.25,
                                                 light={"direction": shadow_tests.ABOVE["direction"]})))
    assert np.abs(term[..., :3]).sum() > 1.2 * np.abs(tf_term[..., :3]).sum()


def variant_of(renderer, vol, sc, labels=None) -> str:
    from server.render.binding import plan_variant, variant_name

    return variant_name({**plan_variant(build_plan(sc, vol, renderer.settings, labels)), "LIGHT_VOLUME": 1})


def test_gradient_opacity_enters_the_light_volume(gl, renderer):
    """The frame meets the targets; the shadow term alone (shadowed minus unshadowed) is off by up to
    3.1e-2 (measured; the rays: <= 2e-2): G(|grad v|) makes the extinction less smooth than the TF's, and
    the volume interpolates T_L between its nodes."""
    vol = volume(two_blobs())
    gop = [[0, 0], [150, 0.2], [400, 1]]
    sc = scene(**shadow_tests.BLOB_KW, light=shadow_tests.ABOVE, gradient_opacity=gop, shadow_method="volume")
    assert variant_of(renderer, vol, sc).endswith("/light-volume")
    img = render(gl, renderer, vol, sc)
    ref = shadow_tests.render_reference(vol.data, vol.geometry, sc, step=0.05)
    rmse, worst = shadow_tests.errors(img, ref)
    assert rmse <= shadow_tests.TARGET_RMSE and worst <= shadow_tests.TARGET_MAX, (rmse, worst)
    plain = scene(**shadow_tests.BLOB_KW, light={"direction": shadow_tests.ABOVE["direction"]},
                  gradient_opacity=gop, sample_distance=0.25)
    term_gl = img - render(gl, renderer, vol, plain)
    term_ref = ref - shadow_tests.render_reference(vol.data, vol.geometry, plain, step=0.05)
    assert np.abs(term_ref).max() > 0.05  # the shadow is there
    assert np.abs(term_gl - term_ref).max() <= 4e-2, np.abs(term_gl - term_ref).max()


def test_a_homogeneous_slab_through_the_volume(gl, renderer):
    """exp(-sigma depth) towards the light: exact at the volume's nodes, so off only by the trilinear
    interpolation between them, at most h^2 / 8 sigma^2 (h = 1 / LIGHT_VOLUME_FACTOR voxel)."""
    vol = volume(ramp().astype(np.float32))
    sc = scene(width=16, height=16, camera=CAM, shading=SHADING, shadow_method="volume",
               transfer_function={"color": [[0, 0.8, 0.6, 0.4]], "opacity": [[0, 0.2]]},
               light={"direction": [-1.0, 0.0, 0.0], "shadows": True})
    plan = build_plan(sc, vol, renderer.settings)
    assert plan.light_volume is not None and plan.light_volume.factor == LIGHT_VOLUME_FACTOR
    img = render(gl, renderer, vol, sc)
    x = pixel_x(sc)
    lit = img[..., 3] > 0.05
    want = shaded(np.exp(-SIGMA * (vol.dims[0] - 1.0 - x[lit])), H_COS)
    got = img[lit][:, :3] / img[lit][:, 3:]
    bound = (1.0 / LIGHT_VOLUME_FACTOR) ** 2 / 8 * SIGMA**2 + 1e-4
    assert np.abs(got - want).max() <= bound, (np.abs(got - want).max(), bound)


def test_the_cache_key_is_what_the_extinction_depends_on_and_never_the_camera(gl, renderer):
    """A camera move reuses the light volume (no build); a change of each input its extinction depends on
    builds a new one."""
    data = two_blobs()
    vol = volume(data)
    second = dataclasses.replace(vol, series=np.stack([data, data * 0.5]), frame=0)
    labels = shadow_tests.upper_labels()
    segs = {"volume_id": labels.id, "segments": [{"label": 1, "color": [0, 0, 0], "opacity": 0.0}]}
    base = dict(width=16, height=16, camera=BLOB_CAM, transfer_function=SMOOTH_TF, shading=SHADING,
                light={"direction": [0.0, 0.0, -1.0], "shadows": True}, shadow_method="volume")

    def key(**change):
        v = change.pop("_volume", vol)
        sc = scene(**{**base, **change})
        return build_plan(sc, v, renderer.settings, labels if "labels" in change else None).light_volume.key

    k0 = key()
    moved = {**BLOB_CAM, "position": [-20, 30, 25]}
    assert key(camera=moved) == k0 and key(width=24, height=24) == k0 and key(samples_per_pixel=4) == k0
    assert key(quality="interactive") == k0  # an interactive orbit and the still frame share it
    changes = {
        "volume": dict(_volume=volume(data)),
        "frame": dict(_volume=second.at_frame(1), frame=1),
        "TF": dict(transfer_function={**SMOOTH_TF, "opacity": [[0, 0], [1000, 0.6]]}),
        "light direction": dict(light={"direction": [0.0, 0.1, -1.0], "shadows": True}),
        "crop": dict(crop={"min": [0, 0, 0], "max": [11, 11, 6.0]}),
        "clip planes": dict(clip_planes=[{"point": [0, 0, 6.0], "normal": [0, 0, -1]}]),
        "labels": dict(labels=segs),
        "gradient opacity": dict(gradient_opacity=[[0, 0], [150, 0.2], [400, 1]]),
        "shadow step": dict(sample_distance=1.0),
    }
    keys = {name: key(**c) for name, c in changes.items()}
    assert all(k != k0 for k in keys.values()), keys
    assert len(set(keys.values())) == len(keys), keys
    # through the renderer: an orbit builds one volume, a new light another
    builds = renderer.light_volumes.builds
    for cam in (BLOB_CAM, moved, {**BLOB_CAM, "position": [30, 30, -10]}):
        render(gl, renderer, vol, scene(**{**base, "camera": cam}))
    render(gl, renderer, vol, scene(**{**base, "camera": moved, "quality": "interactive"}))
    assert renderer.light_volumes.builds == builds + 1
    render(gl, renderer, vol, scene(**{**base, "light": {"direction": [0.0, 0.1, -1.0], "shadows": True}}))
    assert renderer.light_volumes.builds == builds + 2


def test_the_volume_and_the_shadow_rays_agree(gl, renderer):
    vol = volume(two_blobs())
    kw = dict(width=24, height=24, camera=BLOB_CAM, transfer_function=SMOOTH_TF, shading=SHADING,
              light={"direction": LIGHTS["oblique"], "shadows": True})
    a = render(gl, renderer, vol, scene(**kw))
    b = render(gl, renderer, vol, scene(**kw, shadow_method="volume"))
    unshadowed = render(gl, renderer, vol, scene(**{**kw, "light": {"direction": LIGHTS["oblique"]}},
                                                 sample_distance=0.25))
    assert np.abs(a - unshadowed).max() > 0.05  # shadows are there
    assert np.abs(a - b).max() <= shadow_tests.TARGET_MAX and np.array_equal(a[..., 3], b[..., 3])


def test_every_light_volume_build_compiles(gl, renderer):
    """The build program (shaders/lightvol.comp) of every shadowed composite variant a plan can ask for
    with shadow_method "volume": a shader bug in any combination fails here, not at a user's first frame."""
    from server.render.binding import all_variants

    twins = [d for d in all_variants() if d.get("LIGHT_VOLUME")]
    assert len(twins) == 132
    for d in twins:
        build = {k: v for k, v in d.items() if k != "LIGHT_VOLUME"}
        gl.call(lambda ctx, build=build: renderer.programs.light_volume(build), timeout=120)


def test_deleting_a_volume_releases_its_light_volumes(gl, renderer):
    vol = volume(two_blobs())
    sc = scene(width=8, height=8, camera=BLOB_CAM, transfer_function=SMOOTH_TF, shading=SHADING,
               light={"direction": [0.0, 0.0, -1.0], "shadows": True}, shadow_method="volume")
    render(gl, renderer, vol, sc)
    key = build_plan(sc, vol, renderer.settings).light_volume.key
    assert gl.call(lambda ctx: key in renderer.light_volumes)
    renderer.schedule_release(vol.id)
    gl.call(lambda ctx: renderer.release_pending())
    assert not gl.call(lambda ctx: key in renderer.light_volumes._lru)


def test_light_volumes_keep_to_the_gpu_budget(gl, renderer):
    """Light volumes count in VOXCAST_GPU_BUDGET_BYTES with the volume textures: a new one drops older
    light volumes to fit, a volume upload drops them when they fill the budget, and a light volume that
    cannot fit beside the volume being drawn is not built (the frame marches shadow rays, as the variant
    says, and is the rays' frame)."""
    vol, other = volume(two_blobs()), volume(two_blobs()[::-1].copy())
    kw = dict(width=16, height=16, camera=BLOB_CAM, transfer_function=SMOOTH_TF, shading=SHADING)
    lights = [{"direction": d, "shadows": True} for d in ([0.0, 0.0, -1.0], [0.0, 0.1, -1.0])]

    def draw(v, light, shadow_method="volume"):
        plan = build_plan(scene(**kw, light=light, shadow_method=shadow_method), v, renderer.settings)
        frame = gl.call(lambda ctx: renderer.draw(v, plan), timeout=120)
        return frame, plan

    def held():
        return gl.call(lambda ctx: renderer.textures.bytes_used + renderer.light_volumes.nbytes)

    budget = renderer.textures.budget
    gl.call(lambda ctx: (renderer.textures.release_all(), renderer.light_volumes.release()))  # a clean slate
    try:
        first, plan = draw(vol, lights[0])
        lv_bytes = int(np.prod(plan.light_volume.size)) * 4
        assert first.variant.endswith("/light-volume") and other.nbytes < lv_bytes // 2
        # room for the volume, its grids and one light volume: the second light replaces the first
        renderer.textures.budget = held() + lv_bytes // 2
        second, _ = draw(vol, lights[1])
        assert second.variant.endswith("/light-volume")
        assert len(renderer.light_volumes) == 1 and held() <= renderer.textures.budget
        # another volume's upload evicts the volume textures first, then the light volume if it must
        renderer.textures.budget = other.nbytes + lv_bytes // 2
        gl.call(lambda ctx: renderer.textures.get(other))
        assert len(renderer.light_volumes) == 0 and held() <= renderer.textures.budget
        # too small for any light volume beside the volume drawn: shadow rays, the rays' own frame
        renderer.textures.budget = budget
        rays, _ = draw(vol, lights[0], shadow_method="ray")
        renderer.textures.budget = held() + lv_bytes // 4  # evicting `other` leaves < lv_bytes
        fallback, _ = draw(vol, lights[0])
        assert not fallback.variant.endswith("/light-volume") and len(renderer.light_volumes) == 0
        assert held() <= renderer.textures.budget
        assert fallback.variant == rays.variant and np.array_equal(fallback.image, rays.image)
    finally:
        renderer.textures.budget = budget
