"""The pre-integrated TF table (server/core/preintegration.py) against brute-force segment integrals.

The brute force marches the segment (value linear from front to back over world length d) with 2e5
midpoint steps and exact exponentials: C = sum c sigma-weighted T, alpha = 1 - exp(-sum sigma dl).
"""

import numpy as np
import pytest

from server.core.preintegration import (
    build_preintegrated,
    cached_table,
    table_grid,
)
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


def test_grid_integer_data_gets_the_integers_as_nodes():
    assert table_grid((0, 255), True) == (0, 255, 256)
    assert table_grid((3, 200), True) == (3, 200, 198)
    assert table_grid((-1000, 1700), True) == (-1000, 1700, 256)  # too wide: uniform
    assert table_grid((0.0, 1.0), False) == (0.0, 1.0, 256)
    assert table_grid((7, 7), True) == (7, 8.0, 2)  # constant volume


def test_constant_tf_every_entry_is_the_corrected_opacity():
    t = build_preintegrated([[0, 0.9, 0.5, 0.2]], [[0, 0.3]], 2.0, 0.7, (0, 255), True)
    want = opacity_correct(0.3, 0.7, 2.0)
    np.testing.assert_allclose(t.rgba[..., 3], want, atol=2e-7)
    np.testing.assert_allclose(t.rgba[..., :3], np.broadcast_to(np.array([0.9, 0.5, 0.2]) * want, (256, 256, 3)),
                               atol=2e-7)


@pytest.mark.parametrize("tf, rng_", [(CT_TF, (-1000, 1700)), (STEP_SPIKE_TF, (0, 255))])
def test_entries_are_the_exact_segment_integrals(tf, rng_):
    """Self-attenuated colour and exact exponential on every node pair, both directions."""
    d = 0.5
    t = build_preintegrated(tf["color"], tf["opacity"], 1.0, d, rng_, True)
    s = t.lo + np.arange(t.size) * t.resolution
    rng = np.random.default_rng(1)
    pairs = [tuple(rng.integers(0, t.size, 2)) for _ in range(60)] + [(0, t.size - 1), (t.size - 1, 0)]
    worst = max(np.abs(brute(tf, s[i], s[j], d) - t.rgba[j, i]).max() for i, j in pairs)
    assert worst < 2e-5


def test_a_thin_spike_keeps_its_full_integral():
    """Spike of width 0.25 value units inside one table cell: every segment across it has its optical
    depth d / (sb - sf) * integral sigma, whatever the sampling; the point-sampled TF sees 0 at both ends."""
    tf = STEP_SPIKE_TF
    d = 1.0
    t = build_preintegrated(tf["color"], tf["opacity"], 1.0, d, (0, 255), True)
    v = np.linspace(170, 170.25, 200_001)
    integral = np.trapezoid(-np.log1p(-np.interp(v, [170, 170.125, 170.25], [0, 0.9, 0])), v)
    for front, back in ((160, 180), (169, 171), (200, 165)):
        tau = d / abs(back - front) * integral
        a = t.rgba[back, front, 3]
        assert a == pytest.approx(-np.expm1(-tau), rel=1e-4), (front, back)
    assert t.rgba[165, 165, 3] == 0 and t.rgba[175, 175, 3] == 0


def test_a_step_at_a_node_is_exact_for_homogeneous_material():
    tf = STEP_SPIKE_TF
    t = build_preintegrated(tf["color"], tf["opacity"], 1.0, 0.4, (0, 255), True)
    assert t.rgba[100, 100, 3] == pytest.approx(opacity_correct(0.6, 0.4, 1.0), abs=1e-7)  # last point's
    assert t.rgba[99, 99, 3] == pytest.approx(opacity_correct(0.05 * 99 / 100, 0.4, 1.0), abs=1e-7)


def test_bilinear_lookup_error_between_nodes():
    """The table's own error: bilinear interpolation between nodes, against the exact integral at random
    (front, back) off the nodes, for the CT-like TF over [-1000, 1700] (h = 10.6 units), d = 0.5.
    Smooth parts are second order in h (~4e-5 here; 128 nodes 1.5e-4, 512 nodes 1.4e-5); a TF point
    between nodes (the opacity kink at 250) makes the table first order in the cells holding it, within
    d |change of sigma's slope| h / 4 ~ 1.3e-3 (measured 4.4e-4 at (253.5, 246.3)). docs/accuracy.md."""
    tf = CT_TF
    d = 0.5
    t = build_preintegrated(tf["color"], tf["opacity"], 1.0, d, (-1000, 1700), True)
    rng = np.random.default_rng(2)
    pts = rng.uniform(-300, 1300, (80, 2))
    pts[:40, 1] = pts[:40, 0] + rng.uniform(-15, 15, 40)  # near the diagonal: the hardest part
    err = np.array([np.abs(brute(tf, f, b, d, n=20_000) - t.lookup(f, b)).max() for f, b in pts])
    assert err.max() < 1.3e-3
    assert np.sqrt(np.mean(err**2)) < 1e-4
    assert np.median(err) < 2e-5


def test_tables_are_cached_per_tf_length_and_range():
    args = (STEP_SPIKE_TF["color"], STEP_SPIKE_TF["opacity"], 1.0)
    a = cached_table("k", *args, 0.5, (0, 255), True)
    assert cached_table("k", *args, 0.5, (0, 255), True) is a
    assert cached_table("k", *args, 0.25, (0, 255), True) is not a


def test_sharp_tf_rule_for_the_default():
    from server.core.preintegration import tf_is_sharp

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
    assert p.integrator == "preintegrated" and p.preint_table is not None
    assert p.jitter is True
    assert plan(transfer_function=smooth).integrator == "trapezoid"
    assert plan(transfer_function=smooth, preintegration=True).integrator == "preintegrated"
    assert plan(transfer_function=sharp, preintegration=False).integrator == "trapezoid"
    assert plan(transfer_function=sharp, volume_model="emission").integrator == "trapezoid"
    iso = plan(transfer_function=sharp, mode="isosurface", iso_value=50.0)
    assert iso.integrator == "trapezoid" and iso.jitter is False
    assert plan_variant(iso).get("EXACT_VALUES") == 1  # 8-bit data: the binding's choice
    assert plan(transfer_function=sharp, jitter=False).jitter is False
