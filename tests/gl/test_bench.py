"""The benchmark commands a reader is told to run: `voxcast-bench --fps` end to end (tiny), and the
equal-error arithmetic of the peer comparison."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from bench.peer import pareto, time_at_error
from bench.peer_run import aggregate, compare, goal, versus_previous
from bench.run import main

GPU_CHECK = Path(__file__).resolve().parents[2] / "scripts" / "gpu-check.sh"


def test_fps_reports_every_ct_scene_in_both_qualities(tmp_path):
    rc = main(["--fps", "--size", "24", "--ct-size", "20", "--repeats", "2", "--out", str(tmp_path),
               "--mri", str(tmp_path / "no-mri.nii.gz")])
    assert rc == 0
    out = json.loads((tmp_path / "fps.json").read_text())
    assert out["meta"]["volumes"] == {"ct_phantom": [20, 20, 15]} and out["meta"]["gl_renderer"]
    rows = {(r["scene"], r["quality"]): r for r in out["rows"]}
    scenes = {s for s, _ in rows}
    assert scenes == {"ct_composite", "ct_composite_shaded", "ct_mip", "ct_iso_bone"}
    for s in scenes:
        still, inter = rows[(s, "still")], rows[(s, "interactive")]
        assert len(still["warm_ms"]) == 2 and still["fps"] == pytest.approx(1e3 / still["median_ms"])
        assert inter["sample_distance"] == pytest.approx(2 * still["sample_distance"])


def test_fps_times_both_marches_interleaved_and_a_cube_phantom(tmp_path):
    rc = main(["--fps", "--size", "20", "--ct-size", "16", "--ct-depth", "16", "--repeats", "3",
               "--march", "fragment,compute", "--scenes", "ct_composite_shaded,ct_mip",
               "--out", str(tmp_path), "--mri", str(tmp_path / "no-mri.nii.gz")])
    assert rc == 0
    out = json.loads((tmp_path / "fps.json").read_text())
    meta = out["meta"]
    assert meta["volumes"] == {"ct_phantom": [16, 16, 16]} and meta["marches"] == ["fragment", "compute"]
    assert meta["gl_version"] and set(meta["goal"]) == {"fragment", "compute"}
    assert not any(g["met"] for g in meta["goal"].values())  # a goal at 1024x1024 is not judged at 20x20
    assert set(meta["speedup_compute_over_fragment"]) == {"still", "interactive"}
    rows = {(r["scene"], r["quality"], r["march"]): r for r in out["rows"]}
    assert set(rows) == {(s, q, m) for s in ("ct_composite_shaded", "ct_mip")
                         for q in ("still", "interactive") for m in ("fragment", "compute")}
    for r in rows.values():
        assert len(r["warm_ms"]) == len(r["cpu_ms"]) == 3 and r["median_cpu_ms"] > 0
    with pytest.raises(SystemExit, match="--march: vulkan is not one of fragment, compute"):
        main(["--fps", "--size", "8", "--ct-size", "16", "--march", "vulkan", "--out", str(tmp_path)])


def test_pareto_and_time_at_error():
    pts = [(1e-2, 10.0), (5e-3, 40.0), (2e-3, 100.0), (6e-3, 50.0)]  # (6e-3, 50) is beaten by (5e-3, 40)
    assert pareto(pts) == [(2e-3, 100.0), (5e-3, 40.0), (1e-2, 10.0)]
    assert time_at_error(pts, 1e-3) is None  # below every error: not reached
    assert time_at_error(pts, 5e-3) == pytest.approx(40.0)
    assert time_at_error(pts, 1e-1) == 10.0  # above the coarsest point: its time
    mid = time_at_error(pts, (5e-3 * 1e-2) ** 0.5)  # log-log halfway between two front points
    assert mid == pytest.approx((40.0 * 10.0) ** 0.5)


def test_compare_takes_the_level_above_both_floors_and_the_ratio_along_the_peer_front():
    pts = {"voxcast_still": [{"rmse": 1e-3, "ms": 100.0}, {"rmse": 4e-3, "ms": 20.0}],
           "voxcast_interactive": [{"rmse": 5e-3, "ms": 8.0}],
           "vtk_cpu": [{"rmse": 4e-3, "ms": 80.0}, {"rmse": 2e-2, "ms": 16.0}]}
    c = compare(pts)["vtk_cpu"]
    assert c["level"] == pytest.approx(1.1 * 4e-3)  # VTK's floor is the larger
    w = math.log(1.1) / math.log(2e-2 / 4e-3)  # log-log between VTK's two points
    assert c["peer_ms"] == pytest.approx(80.0 * (16.0 / 80.0) ** w)
    assert c["voxcast_ms"] < c["voxcast_still_ms"]  # the interactive point is the faster service setting
    lo, hi = c["ratio_along_peer_front"]
    assert lo == pytest.approx(16.0 / 8.0) and hi == pytest.approx(80.0 / 20.0)


def test_goal_is_voxcast_at_vtk_gpus_error_over_vtk_cpus_best_frame():
    pts = {"voxcast_still": [{"rmse": 1e-3, "ms": 60.0, "d_voxels": 1.0},
                             {"rmse": 4e-3, "ms": 20.0, "d_voxels": 8.0}],
           "vtk_gpu": [{"rmse": 2e-3, "ms": 300.0}],
           "vtk_cpu": [{"rmse": 1e-2, "ms": 50.0}, {"rmse": 3e-2, "ms": 10.0}]}
    g = goal(pts)
    assert g["level"] == pytest.approx(1.1 * 2e-3)  # VTK GPU's floor is above voxcast's
    w = math.log(2.2e-3 / 1e-3) / math.log(4e-3 / 1e-3)
    assert g["voxcast"] == pytest.approx(60.0 * (20.0 / 60.0) ** w)
    cw = math.log(1.1) / math.log(3.0)  # VTK CPU at 1.1 times its own floor
    assert g["vtk_cpu"] == pytest.approx(50.0 * (10.0 / 50.0) ** cw)
    assert g["ratio"] == pytest.approx(g["voxcast"] / g["vtk_cpu"]) and g["met"] is (g["ratio"] <= 0.5)
    # the floor: the cheapest still frame (8 voxels, 20 ms) over the goal's time, half VTK CPU's
    assert g["floor"]["d_voxels"] == 8.0 and g["floor"]["rmse_over_level"] == pytest.approx(4e-3 / 2.2e-3)
    assert g["floor"]["over_goal"] == pytest.approx(20.0 / (0.5 * g["vtk_cpu"]))
    assert goal({"voxcast_still": pts["voxcast_still"], "vtk_cpu": pts["vtk_cpu"]}) is None  # no GPU peer


def test_aggregate_takes_the_median_of_round_medians_and_their_spread():
    p = aggregate({"rmse": 1e-3, "rounds": [{"ms": 10.0, "ms_all": [9.0, 10.0, 12.0]},
                                            {"ms": 14.0, "ms_all": [14.0]},
                                            {"ms": 12.0, "ms_all": [11.0, 13.0]}]})
    assert p["ms"] == 12.0 and p["ms_spread"] == pytest.approx(4.0 / 12.0) and p["ms_min"] == 9.0


def test_versus_previous_compares_the_same_curve_step_and_size():
    entry = {"scene": "ct_mip", "size": 512, "points": {
        "voxcast_still": [{"d_voxels": 1.0, "rmse": 1e-3, "render_ms_min": 60.0},
                          {"d_voxels": 2.0, "rmse": 2e-3, "render_ms_min": 30.0}],
        "vtk_cpu": [{"d_voxels": 1.0, "rmse": 5e-3, "ms": 10.0}]}}
    previous = {"meta": {"size": 512}, "scenes": [{"scene": "ct_mip", "points": {
        "voxcast_still": [{"d_voxels": 1.0, "rmse": 1e-3, "ms": 50.0},
                          {"d_voxels": 2.0, "rmse": 2e-3, "ms": 40.0}],
        "vtk_cpu": [{"d_voxels": 1.0, "rmse": 5e-3, "ms": 1.0}]}}]}
    v = versus_previous(entry, previous)
    assert v["points"] == 2 and v["worst_point"] == (pytest.approx(1.2), "voxcast_still", 1.0)
    assert v["front_ratio"] == [pytest.approx(0.75), pytest.approx(1.2)]
    assert versus_previous({**entry, "size": 192}, previous) is None  # the previous run had 512 only


def test_the_local_dry_run_times_both_paths_and_records_the_card(tmp_path):
    """scripts/gpu-check.sh --local at a tiny size: the GPU run's command on llvmpipe, end to end."""
    env = {**os.environ, "OUT": str(tmp_path), "PYTHON": sys.executable}
    cmd = ["bash", str(GPU_CHECK), "--local", "--size", "16", "--ct-size", "16", "--ct-depth", "16",
           "--repeats", "1"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env, check=False)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    assert {p.name for p in tmp_path.iterdir()} >= {"card.txt", "fps.json", "fps.log"}
    fps = json.loads((tmp_path / "fps.json").read_text())
    assert fps["meta"]["marches"] == ["fragment", "compute"] and fps["meta"]["gl_version"]
    assert fps["meta"]["volumes"]["ct_phantom"] == [16, 16, 16]
    assert "mri_ch2" in fps["meta"]["volumes"]  # the real MRI from the repository
    assert {r["march"] for r in fps["rows"]} == {"fragment", "compute"}
    assert "goal (>= 60 frames/s" in (tmp_path / "fps.log").read_text()


def test_plan_ab_draws_each_value_of_a_plan_field_in_turn():
    from bench.plan_ab import field_value, measure

    assert field_value("termination", "1e-3") == 1e-3
    rows = measure("termination", [1e-4, 0.5], ["ct_composite"], [16], {"quality": "interactive"},
                   repeats=2, ct_size=16, reference=True)
    assert [(r["scene"], r["size"], r["base_value"]) for r in rows] == [("ct_composite", 16, 1e-3)]
    first, loose = rows[0]["values"]
    assert (first["value"], first["ratio"], first["max_diff"]) == (1e-4, 1.0, 0.0)
    assert loose["max_diff"] > 0.01 and loose["rmse"] > first["rmse"] > 0  # stopping at T < 0.5 shows


def test_inner_loop_compares_against_the_shader_tree_it_is_given(tmp_path):
    import shutil

    from bench.inner_loop import measure
    from server.render.shaders import SHADER_DIR

    same, dimmer = tmp_path / "same", tmp_path / "dimmer"
    shutil.copytree(SHADER_DIR, same)
    shutil.copytree(SHADER_DIR, dimmer)
    march = dimmer / "common" / "march.glsl"
    text = march.read_text()
    assert "return sum / float(u_spp);" in text
    march.write_text(text.replace("return sum / float(u_spp);", "return 0.5 * sum / float(u_spp);"))
    points = [("ct_mip", 8.0), ("ct_composite", 2.0)]
    for tree, differs in ((same, False), (dimmer, True)):
        rows = measure(points, [16], repeats=2, ct_size=16, against=tree, reference=True)
        assert [(r["scene"], r["voxels"], r["size"]) for r in rows] == [("ct_mip", 8.0, 16),
                                                                        ("ct_composite", 2.0, 16)]
        for r in rows:
            assert (r["max_diff"] > 0.01) is differs, (tree, r)
            assert r["samples"] > 0 and r["this"]["samples_per_s"] > 0 and r["cpu_ratio"] > 0
            assert (r["against"]["rmse"] > r["this"]["rmse"]) is differs
        assert rows[0]["variant"] == "mip/linear"


def test_preint_convergence_twins_are_the_gl_integrators_in_float64():
    """bench.preint_convergence's float64 twins reproduce the GL's two integrators on the CT phantom to
    float32 rounding (the claim docs/accuracy.md's "Pre-integration on a smooth TF" rests on), and its
    chord-free twin is closer to the reference than the chord's."""
    import dataclasses

    import numpy as np

    from bench.preint_convergence import rmse, twin
    from bench.run import GLBench, load_bench
    from bench.scenes import MRI_PATH, scene_of
    from server.core.reference import render_reference
    from server.render.plan import build_plan

    vols, scenes, volumes = load_bench(24, MRI_PATH, "ct_composite")
    bv, vol = vols["ct_phantom"], volumes["ct_phantom"]
    body = {**scenes[0].scene, "width": 12, "height": 12}
    ref = render_reference(bv.data, bv.geometry, scene_of(body), step=0.125)
    gl = GLBench()
    try:
        for pre in (False, True):
            plan = build_plan(scene_of({**body, "sample_distance": 1.0, "preintegration": pre,
                                        "jitter": False,
                                        "format": "npy"}), vol, gl.settings)
            img = gl.frames(vol, dataclasses.replace(plan, termination=0.0), 0)[0].astype(np.float64)
            tw = twin(bv.data, bv.geometry, scene_of(body), 1.0, pre)
            assert rmse(img, tw) < 5e-6 and np.abs(img - tw).max() < 5e-5, pre  # measured 9e-7, 6e-6
            assert rmse(tw, ref) > 1e-4  # the integrators' own error, far above their rounding
        free = twin(bv.data, bv.geometry, scene_of(body), 1.0, True, split=8)
        assert rmse(free, ref) < rmse(tw, ref) / 4
    finally:
        gl.close()
