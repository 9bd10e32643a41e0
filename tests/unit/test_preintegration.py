"""Exact segment integration over the TF's pieces (server/core/preintegration.py) and the linear-field
truth (server/core/reference_linear.py), against brute-force integrals.

The brute force marches a segment (value linear from front to back over world length d) with 2e5
midpoint steps and exact exponentials: C = sum c sigma-weighted T, alpha = 1 - exp(-sum sigma dl).
"""

import numpy as np
import pytest

from server.core.preintegration import (
    integrate_part,
    integrate_segments,
    mean_extinction,
    tf_is_sharp,
    tf_pieces,
)
from server.core.reference_linear import composite_linear
from server.core.transfer import evaluate, opacity_correct

CT_TF = {
    "color": [[-1000, 0, 0, 0], [-100, 0.8, 0.45, 0.3], [100, 0.95, 0.75, 0.6], [300, 1, 1, 0.95]],
    "opacity": [[-1000, 0], [-200, 0], [20, 0.02], [80, 0.03], [250, 0.3], [1200, 0.8]],
}
# a step at 100 (0.05 below, 0.6 at and above) and a spike of width 0.25 at 170 under a colour ramp
STEP_SPIKE_TF = {
    "color": [[0, 0, 0, 1], [255, 1, 0.5, 0]],
    "opacity": [[0, 0], [100, 0.05], [100, 0.6], [150, 0.6], [150, 0.0], [170, 0.0], [170.125, 0.9],
                [170.25, 0.0]],
}


def brute(tf, front, back, d, unit=1.0, n=200_000):
    x = (np.arange(n) + 0.5) / n
    rgba = evaluate(tf["color"], tf["opacity"], front + (back - front) * x)
    with np.errstate(divide="ignore"):
        dtau = -np.log1p(-rgba[:, 3]) / unit * (d / n)
    before = np.concatenate([[0.0], np.cumsum(dtau)[:-1]])
    c = (rgba[:, :3] * (np.exp(-before) * -np.expm1(-dtau))[:, None]).sum(axis=0)
    return np.append(c, -np.expm1(-dtau.sum()))


def segment(tf, front, back, d, unit=1.0):
    return integrate_segments(tf_pieces(tf["color"], tf["opacity"]), front, back, d, unit)


def test_pieces_carry_one_sided_limits_and_the_constant_ends():
    p = tf_pieces(STEP_SPIKE_TF["color"], STEP_SPIKE_TF["opacity"])
    assert p.lo[0] == -np.inf and p.hi[-1] == np.inf
    k = int(np.flatnonzero(p.lo == 100)[0])
    assert p.rgba_hi[k - 1, 3] == 0.05 and p.rgba_lo[k, 3] == 0.6  # the step: below, then at and above
    assert p.piece_of(100.0) == k  # the value AT the step is the last point's
    assert p.piece_of(99.999) == k - 1
    np.testing.assert_array_equal(p.rgba_lo[0], p.rgba_hi[0])  # constant below the first point
    np.testing.assert_allclose(p.at(np.array([k]), 125.0)[0], evaluate(*STEP_SPIKE_TF.values(), 125.0))


def test_mean_extinction_is_the_exact_mean_including_alpha_one_ends():
    rng = np.random.default_rng(3)
    a = rng.uniform(0, 1, (200, 2))
    a[:20, 1] = 1.0  # ramps to opacity 1: -ln(1 - alpha) is infinite at the end, its mean finite
    a[20:40, 1] = a[20:40, 0] + rng.uniform(-1e-4, 1e-4, 20).clip(-a[20:40, 0], 1 - a[20:40, 0])  # series
    t = (np.arange(400_000) + 0.5) / 400_000
    for a0, a1 in a:
        want = np.mean(-np.log1p(-(a0 + (a1 - a0) * t)))
        assert mean_extinction(a0, a1) == pytest.approx(want, rel=2e-4, abs=1e-12), (a0, a1)
    assert mean_extinction(1.0, 1.0) == np.inf
    assert mean_extinction(0.0, 0.0) == 0.0


def test_constant_tf_is_the_corrected_opacity_for_any_segment():
    tf = {"color": [[0, 0.9, 0.5, 0.2]], "opacity": [[0, 0.3]]}
    got = segment(tf, np.array([3.0, 200.0, 7.0]), np.array([250.0, 1.0, 7.0]), 0.7, 2.0)
    want = opacity_correct(0.3, 0.7, 2.0)
    np.testing.assert_allclose(got[:, 3], want, atol=1e-14)
    np.testing.assert_allclose(got[:, :3], np.outer([want] * 3, [0.9, 0.5, 0.2]), atol=1e-14)


@pytest.mark.parametrize("tf", [CT_TF, STEP_SPIKE_TF])
def test_segments_match_brute_force_in_both_directions(tf):
    """Self-attenuated colour and exact exponential, for segments crossing steps, spikes and kinks."""
    rng = np.random.default_rng(1)
    lo, hi = (-1000, 1700) if tf is CT_TF else (0, 255)
    pairs = rng.uniform(lo, hi, (40, 2))
    pairs[:10, 1] = pairs[:10, 0] + rng.uniform(-15, 15, 10)
    pairs = np.concatenate([pairs, [[160, 180], [169.9, 170.3], [200, 165], [90, 110], [100, 100],
                                    [99, 99]]])
    for d in (0.25, 1.0, 4.0):
        got = segment(tf, pairs[:, 0], pairs[:, 1], d)
        for (f, b), g in zip(pairs, got):
            want = brute(tf, f, b, d)
            np.testing.assert_allclose(g, want, atol=2e-5 * max(1.0, d), err_msg=f"{f} -> {b}, d {d}")


def test_homogeneous_material_at_a_step_takes_the_last_point():
    got = segment(STEP_SPIKE_TF, np.array([100.0, 99.0]), np.array([100.0, 99.0]), 0.4)
    assert got[0, 3] == pytest.approx(opacity_correct(0.6, 0.4, 1.0), abs=1e-14)
    assert got[1, 3] == pytest.approx(opacity_correct(0.05 * 99 / 100, 0.4, 1.0), abs=1e-14)


def test_a_thin_spike_keeps_its_full_integral_at_any_data_range():
    """The optical depth of a segment across a spike is d / |v1 - v0| * integral sigma dv exactly, and the
    result does not depend on where the data lie or how wide their range is: the same TF shifted by
    +-3e4 and scaled by 257 (uint16 data) gives the same segments scaled alike."""
    tf = STEP_SPIKE_TF
    v = np.linspace(170, 170.25, 200_001)
    integral = np.trapezoid(-np.log1p(-np.interp(v, [170, 170.125, 170.25], [0, 0.9, 0])), v)
    pairs = np.array([[160.0, 180.0], [169.0, 171.0], [200.0, 165.0]])
    got = segment(tf, pairs[:, 0], pairs[:, 1], 1.0)
    tau = 1.0 / np.abs(pairs[:, 1] - pairs[:, 0]) * integral
    np.testing.assert_allclose(got[:, 3], -np.expm1(-tau), rtol=1e-6)
    for shift, scale in ((3e4, 1.0), (-3e4, 1.0), (0.0, 257.0)):
        moved = {"color": [[x * scale + shift, *c] for x, *c in tf["color"]],
                 "opacity": [[x * scale + shift, a] for x, a in tf["opacity"]]}
        again = segment(moved, pairs[:, 0] * scale + shift, pairs[:, 1] * scale + shift, 1.0)
        np.testing.assert_allclose(again, got, atol=1e-9)


def test_the_colour_rule_inside_one_piece():
    """Constant colour: exact. Colour changing across the part (c from 0 to 1): measured over random
    parts (alpha 0..1 at both ends, depth 1e-3 .. 30): error at most 0.11 of the colour change (0.102
    measured), 2.8e-4 on average where alpha < 0.9 and the depth < 3, second order for small depth, and
    7e-5 where the extinction is nearly constant."""
    rng = np.random.default_rng(0)
    n = 3000
    a = rng.uniform(0, 1, (n, 2))
    a[: n // 2] *= 0.05
    length = 10 ** rng.uniform(-3, 1.5, n)
    fa = np.stack([np.zeros(n), np.zeros(n), np.zeros(n), a[:, 0]], axis=1)
    fb = np.stack([np.ones(n), np.zeros(n), np.zeros(n), a[:, 1]], axis=1)
    c, alpha = integrate_part(fa, fb, length, 1.0)
    # truth: the same part cut into 2000 sub-parts with their exact depths and midpoint colours
    k = 2000
    t = np.arange(k + 1) / k
    ak = a[:, :1] + (a[:, 1:] - a[:, :1]) * t
    dtau = (length / k)[:, None] * mean_extinction(ak[:, :-1], ak[:, 1:])
    before = np.concatenate([np.zeros((n, 1)), np.cumsum(dtau, axis=1)[:, :-1]], axis=1)
    want = np.sum(0.5 * (t[:-1] + t[1:]) * np.exp(-before) * -np.expm1(-dtau), axis=1)
    np.testing.assert_allclose(alpha, -np.expm1(-dtau.sum(axis=1)), atol=1e-12)
    err = np.abs(c[:, 0] - want)
    moderate = (a.max(axis=1) < 0.9) & (dtau.sum(axis=1) < 3)
    assert err.max() < 0.11
    assert err[moderate].mean() < 3e-4
    near_constant = np.abs(a[:, 0] - a[:, 1]) < 1e-2
    assert err[near_constant].max() < 1e-4
    small = dtau.sum(axis=1) < 1e-2
    assert np.all(err[small] < 0.05 * dtau.sum(axis=1)[small] + 1e-12)
    c_const, _ = integrate_part(fa * [0, 0, 0, 1] + [0.7, 0, 0, 0], fb * [0, 0, 0, 1] + [0.7, 0, 0, 0],
                                length, 1.0)
    np.testing.assert_allclose(c_const[:, 0], 0.7 * alpha, atol=1e-14)


def test_linear_truth_matches_brute_force_and_converges():
    tf = STEP_SPIKE_TF
    ends = np.array([[0.0, 255.0], [250.0, 60.0], [169.0, 172.0], [100.0, 100.0]])
    length = np.array([24.0, 10.0, 3.0, 2.0])
    got = composite_linear(tf["color"], tf["opacity"], 1.0, ends[:, 0], ends[:, 1], length)
    for (f, b), d, g in zip(ends, length, got):
        np.testing.assert_allclose(g, brute(tf, f, b, d, n=1_000_000), atol=3e-6)
    coarse = composite_linear(tf["color"], tf["opacity"], 1.0, ends[:, 0], ends[:, 1], length, parts=100)
    fine = composite_linear(tf["color"], tf["opacity"], 1.0, ends[:, 0], ends[:, 1], length, parts=800)
    assert np.abs(fine - got).max() < np.abs(coarse - got).max() / 8 + 1e-12


def test_linear_truth_of_an_opaque_plateau_is_its_entry_colour():
    tf = {"color": [[0, 0, 0, 1], [10, 1, 0, 0]], "opacity": [[4, 0], [5, 1], [6, 1], [7, 0]]}
    got = composite_linear(tf["color"], tf["opacity"], 1.0, np.array([0.0]), np.array([10.0]),
                           np.array([5.0]))
    assert got[0, 3] == 1.0
    # the ramp up to the plateau (finite depth: -ln(1 - alpha) is integrable), then the plateau's face
    # takes all that is left, with the colour there
    ramp = brute({"color": tf["color"], "opacity": [[4, 0], [5, 1 - 1e-12]]}, 0.0, 5.0, 2.5, n=2_000_000)
    assert 0.3 < ramp[3] < 0.5
    want = ramp[:3] + (1 - ramp[3]) * evaluate(tf["color"], tf["opacity"], 5.0)[:3]
    np.testing.assert_allclose(got[0, :3], want, atol=1e-4)


def test_sharp_tf_rule_for_the_default():
    assert tf_is_sharp([[0, 0], [100, 0.05], [100, 0.6]], (0, 255))  # a step
    assert tf_is_sharp(CT_TF["opacity"], (-1000, 1700))  # a 60-unit piece: 2 % of the range
    assert not tf_is_sharp([[0, 0], [30, 0], [70, 0.05], [140, 0.15], [255, 0.5]], (0, 255))  # >= 16 %
    assert not tf_is_sharp([[0, 0], [10, 0]], (0, 255))  # flat pieces are no features
    assert not tf_is_sharp([[500, 0], [500, 1]], (0, 100))  # a step outside the data
    assert not tf_is_sharp([[0, 0.3]], (0, 255))


def test_plan_picks_preintegration_and_jitter_per_scene(tmp_path):
    """The defaults the service applies (server/render/plan.py): pre-integration for sharp TFs only,
    always as asked when given, never outside composite's emission_absorption / absorption; jitter in
    composite only."""
    from server.api.schemas import Scene
    from server.config import Settings
    from server.render.binding import plan_variant
    from server.render.plan import build_plan
    from server.volumes.model import Geometry, Volume

    vol = Volume("v1", "v", np.arange(4 * 5 * 6, dtype=np.uint8).reshape(4, 5, 6) * 2, Geometry())
    settings = Settings(data_dir=tmp_path, demo_volume=False)
    cam = {"position": [20, 20, 20], "target": [2.5, 2, 1.5], "up": [0, 0, 1]}
    sharp = {"color": [[0, 1, 1, 1]], "opacity": [[0, 0], [100, 0], [100, 0.5]]}
    smooth = {"color": [[0, 1, 1, 1]], "opacity": [[0, 0], [240, 0.5]]}

    def plan(**kw):
        return build_plan(Scene.model_validate({"camera": cam, "width": 8, "height": 8, **kw}).to_core(), vol,
                          settings)

    p = plan(transfer_function=sharp)
    assert p.integrator == "preintegrated" and p.preint_pieces is not None
    assert p.jitter is True
    assert plan(transfer_function=smooth).integrator == "trapezoid"
    assert plan(transfer_function=smooth, preintegration=True).integrator == "preintegrated"
    assert plan(transfer_function=sharp, preintegration=False).integrator == "trapezoid"
    assert plan(transfer_function=sharp, volume_model="emission").integrator == "trapezoid"
    iso = plan(transfer_function=sharp, mode="isosurface", iso_value=50.0)
    assert iso.integrator == "trapezoid" and iso.jitter is False
    assert plan_variant(iso).get("EXACT_VALUES") == 1  # 8-bit data: the binding's choice
    assert plan(transfer_function=sharp, jitter=False).jitter is False
