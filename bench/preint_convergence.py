"""Does each composite integrator converge, and to what? `python -m bench.preint_convergence`.

The question (docs/accuracy.md, "Pre-integration on a smooth TF"): on the Colin27 MRI composite the
pre-integrated frame is further from the reference than the point-sampled trapezoid at the same step.
Three explanations are told apart here, per sample distance d (voxels) and integrator:

* GL: the service's frame (`npy`, float32, jitter off, early termination off so nothing but the
  integrator is measured), its RMSE over R, G, B, A against the float64 reference (server/core/reference.py,
  midpoint rule) at two steps, `--ref` voxels (default a quarter and an eighth): if both integrators tend
  to the same reference at second order, they model the same integral (no model difference), and if the
  two references agree far below the errors, the reference is converged (it favours neither).
* twin: the same integrator in float64 on the same rays and samples (samples at t_enter + k d and at
  t_exit, values from the exact trilinear field, the TF point-sampled for the trapezoid or its pieces
  integrated exactly along the chord for pre-integration: server/core/preintegration.py, the shader's
  twin). GL within float32 rounding of its twin means the shader computes that method: the error left is
  the method's, not a bug.
* twin's chord: pre-integration whose value runs along the true trilinear field instead of the chord
  (each segment cut into `--chord-split` parts at true values). What this removes is the chord error.

`--optical-depth`: the leading-order account, per ray (every `--ray-stride`-th pixel) and d, of the optical
depth tau = integral sigma alone (float64, no GL): the errors of the trapezoid and of pre-integration
against a fine midpoint sum (d / 64), and their difference against the prediction
tau_pre - tau_trap = -(d^2 / 12) integral sigma''(v) v'^2 ds (docs/accuracy.md), sigma'' = m^2 / (1 - alpha)^2
inside a TF piece of slope m plus, at each TF point the value crosses, the jump of sigma' times |v'|.

`--frontier`: error against CPU time instead, as the service renders (jitter and early termination at
its defaults): per (integrator, d) the median process CPU ms of `--repeats` warm frames, all the
settings' frames taken in turn (A B C ... A B C ...) so the load moves them alike, and the RMSE of the
float frame (RGBA) and of the 8-bit frame (RGB, as bench.inner_loop's `--reference`) against the finest
reference: which integrator is cheaper at each error level.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time

import numpy as np

from bench.peer import quantise, rgb_rmse
from bench.run import GLBench, load_bench
from bench.scenes import MRI_PATH, scene_of
from server.core.preintegration import integrate_segments, tf_pieces
from server.core.reference import render_reference
from server.core.reference_rays import camera_rays, clip_to_box
from server.core.reference_tf import FieldRef, TransferFunctionRef
from server.render.plan import build_plan


def rmse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean((np.asarray(a, np.float64) - b) ** 2)))


def twin(data, geometry, scene, d_world: float, pre: bool, split: int = 1, chunk: int = 256) -> np.ndarray:
    """The GL's march in float64 (jitter and early termination off, emission_absorption, no shading):
    (H, W, 4). `split` > 1 (pre-integration only): each segment integrated as `split` parts whose ends
    are true trilinear values (the chord error removed to 1 / split^2)."""
    field = FieldRef(data, geometry)
    tf = TransferFunctionRef(scene.transfer_function)
    tfs = scene.transfer_function
    pieces = tf_pieces(tfs.color, tfs.opacity)
    ud = float(tfs.unit_distance)
    h, w = scene.height, scene.width
    out = np.zeros((h * w, 4))
    flat = np.arange(h * w)
    bg = np.asarray(scene.background, dtype=np.float64)
    for s in range(0, h * w, chunk):
        pix = flat[s:s + chunk]
        o_w, d_w = camera_rays(scene, pix // w, pix % w, np.array([0.5, 0.5]))
        o = geometry.world_to_index(o_w)
        dd = (d_w @ field.D) / field.spacing
        t0, t1, hit = clip_to_box(o, dd, field.hi)
        for r in np.flatnonzero(hit):
            n = int(np.floor((t1[r] - t0[r]) / d_world))
            t = t0[r] + d_world * np.arange(n + 1)
            if t1[r] - t[-1] > 1e-9 * d_world:
                t = np.append(t, t1[r])
            if split > 1:
                t = np.concatenate([t[:-1, None] + (t[1:] - t[:-1])[:, None] * np.arange(split) / split,
                                    t[-1:, None]], axis=None).ravel()
            v = field.value(o[r] + t[:, None] * dd[r])
            ln = np.diff(t)
            if pre:
                seg = integrate_segments(pieces, v[:-1], v[1:], ln, ud)
                trans = np.concatenate([[1.0], np.cumprod(1.0 - seg[:, 3])])
                col = (trans[:-1, None] * seg[:, :3]).sum(axis=0)
            else:
                sig = tf.sigma(v)
                cs = tf.color(v) * sig[:, None]
                tot = sig[:-1] + sig[1:]
                tau = 0.5 * tot * ln
                a = -np.expm1(-tau)
                trans = np.concatenate([[1.0], np.cumprod(1.0 - a)])
                with np.errstate(invalid="ignore", divide="ignore"):
                    mean_c = np.where(tot[:, None] > 0,
                                      (cs[:-1] + cs[1:]) / np.where(tot > 0, tot, 1)[:, None],
                                      0.0)
                col = (trans[:-1, None] * mean_c * a[:, None]).sum(axis=0)
            out[pix[0] + r, :3] = col + trans[-1] * bg
            out[pix[0] + r, 3] = 1.0 - trans[-1]
        miss = pix[~hit]
        out[miss, :3] = bg
    return out.reshape(h, w, 4)


def optical_depth(data, geometry, scene, d_world: float, stride: int = 7) -> np.ndarray:
    """Per ray (every `stride`-th pixel): (tau_pre - tau, tau_trap - tau, tau_pre - tau_trap, predicted
    difference) at step `d_world`, tau from the midpoint rule at d / 64 (module doc)."""
    field = FieldRef(data, geometry)
    tf = TransferFunctionRef(scene.transfer_function)
    tfs = scene.transfer_function
    pieces = tf_pieces(tfs.color, tfs.opacity)
    ud = float(tfs.unit_distance)
    op = np.asarray(tfs.opacity, dtype=np.float64)
    if np.any(np.diff(op[:, 0]) <= 0):
        raise ValueError("--optical-depth takes opacity points at distinct values (no steps)")
    slopes = np.r_[0.0, np.diff(op[:, 1]) / np.diff(op[:, 0]), 0.0]  # left of point i: [i], right: [i + 1]
    w = scene.width
    pix = np.arange(scene.height * w)[::stride]
    o_w, d_w = camera_rays(scene, pix // w, pix % w, np.array([0.5, 0.5]))
    o = geometry.world_to_index(o_w)
    dd = (d_w @ field.D) / field.spacing
    t0, t1, hit = clip_to_box(o, dd, field.hi)
    rows = []
    for r in np.flatnonzero(hit):
        n = int(np.floor((t1[r] - t0[r]) / d_world))
        t = t0[r] + d_world * np.arange(n + 1)
        if t1[r] - t[-1] > 1e-9 * d_world:
            t = np.append(t, t1[r])
        v = field.value(o[r] + t[:, None] * dd[r])
        ln = np.diff(t)
        sig = tf.sigma(v)
        trap = float(np.sum(0.5 * (sig[:-1] + sig[1:]) * ln))
        pre = float(np.sum(-np.log1p(-integrate_segments(pieces, v[:-1], v[1:], ln, ud)[:, 3])))
        tt = np.linspace(t0[r], t1[r], int((t1[r] - t0[r]) / (d_world / 64)) + 2)
        vv = field.value(o[r] + tt[:, None] * dd[r])
        vp = np.gradient(vv, tt)
        tm, dl = 0.5 * (tt[1:] + tt[:-1]), np.diff(tt)
        vm, vpm = field.value(o[r] + tm[:, None] * dd[r]), 0.5 * (vp[1:] + vp[:-1])
        exact = float(np.sum(tf.sigma(vm) * dl))
        piece = np.clip(np.searchsorted(op[:, 0], vm, side="right"), 0, len(op))
        bend = float(np.sum((slopes[piece] / (1.0 - tf.alpha(vm))) ** 2 * vpm**2 * dl)) / ud
        for i, k in enumerate(op[:, 0]):
            cross = np.flatnonzero((vv[:-1] - k) * (vv[1:] - k) < 0)
            bend += (slopes[i + 1] - slopes[i]) / (1.0 - op[i, 1]) / ud * float(np.sum(np.abs(vp[cross])))
        rows.append((pre - exact, trap - exact, pre - trap, -(d_world**2 / 12) * bend))
    return np.array(rows)


def frontier(gl: GLBench, vol, body: dict, hmin: float, distances: list[float], ref: np.ndarray, rows,
             repeats: int) -> None:
    """Prints per (integrator, d) the median CPU ms per warm frame and the frame's errors (module doc)."""
    configs = [(pre, dv) for pre in (False, True) for dv in distances]
    plans = {c: build_plan(scene_of({**body, "sample_distance": c[1] * hmin, "preintegration": c[0],
                                     "format": "npy"}), vol, gl.settings) for c in configs}

    def frame(c) -> tuple[np.ndarray, float]:
        t = time.process_time()
        img = gl.frames(vol, plans[c], 0)[0]
        return img, (time.process_time() - t) * 1e3

    last = {c: frame(c)[0] for c in configs}  # warm-up (and compile)
    cpu: dict = {c: [] for c in configs}
    for _ in range(repeats):
        for c in configs:
            last[c], ms = frame(c)
            cpu[c].append(ms)
    print(f"{'integrator':>10} {'d':>6} {'CPU ms':>8} {'RMSE float RGBA':>16} {'RMSE 8-bit RGB':>15}")
    for c in configs:
        img = last[c].astype(np.float64)[rows]
        print(f"{'pre-int' if c[0] else 'trapezoid':>10} {c[1]:6g} {np.median(cpu[c]):8.1f} "
              f"{rmse(img, ref):16.3e} {rgb_rmse(quantise(img[..., :3]), ref):15.3e}", flush=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.preint_convergence",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", default="mri_composite")
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--rows", default="", help="a band of rows 'a:b' of the frame (cheaper), default all")
    ap.add_argument("--distances", default="4,2,1,0.5,0.25,0.125")
    ap.add_argument("--ref", default="0.25,0.125", help="reference steps, voxels")
    ap.add_argument("--twin", default="4,2,1,0.5", help="distances at which to run the float64 twins")
    ap.add_argument("--chord-split", type=int, default=8)
    ap.add_argument("--ct-size", type=int, default=96)
    ap.add_argument("--frontier", action="store_true", help="CPU ms and error per setting (module doc)")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--optical-depth", action="store_true", help="tau's errors per ray (module doc)")
    ap.add_argument("--ray-stride", type=int, default=7)
    args = ap.parse_args(argv)
    load0 = os.getloadavg()[0]
    vols, scenes, volumes = load_bench(args.ct_size, MRI_PATH, args.scene)
    bs = scenes[0]
    bv, vol = vols[bs.volume], volumes[bs.volume]
    hmin = float(min(vol.geometry.spacing))
    body = {**bs.scene, "width": args.size, "height": args.size}
    rows = slice(*map(int, args.rows.split(":"))) if args.rows else slice(None)
    if args.optical_depth:
        print(f"{'d':>6} {'rays':>5} {'RMS tau_pre - tau':>18} {'RMS tau_trap - tau':>19} {'mean pre':>10} "
              f"{'mean trap':>10} {'RMS pre - trap':>15} {'RMS predicted':>14} {'corr':>6} {'fit':>6}")
        for dv in map(float, args.distances.split(",")):
            a = optical_depth(bv.data, bv.geometry, scene_of(body), dv * hmin, args.ray_stride)
            ms = np.sqrt(np.mean(a**2, axis=0))
            print(f"{dv:6g} {len(a):5d} {ms[0]:18.3e} {ms[1]:19.3e} {a[:, 0].mean():10.2e} "
                  f"{a[:, 1].mean():10.2e} {ms[2]:15.3e} {ms[3]:14.3e} "
                  f"{np.corrcoef(a[:, 2], a[:, 3])[0, 1]:6.3f} "
                  f"{np.sum(a[:, 2] * a[:, 3]) / np.sum(a[:, 3] ** 2):6.3f}", flush=True)
        print(f"({args.scene}, {args.size} x {args.size} px, every {args.ray_stride}th ray; fit: the "
              f"least-squares factor of the prediction; load {load0:.2f} -> {os.getloadavg()[0]:.2f})")
        return 0
    refs = {}
    for rv in map(float, args.ref.split(",")):
        t = time.process_time()
        refs[rv] = render_reference(bv.data, bv.geometry, scene_of(body), step=rv * hmin)[rows]
        print(f"reference at {rv:g} voxel: {time.process_time() - t:.0f} CPU s", flush=True)
    rv = sorted(refs)
    for a, b in zip(rv, rv[1:]):
        print(f"references {b:g} vs {a:g} voxel: RMSE {rmse(refs[a], refs[b]):.2e}")
    gl = GLBench()
    if args.frontier:
        try:
            frontier(gl, vol, body, hmin, list(map(float, args.distances.split(","))), refs[rv[0]], rows,
                     args.repeats)
        finally:
            gl.close()
        print(f"({args.scene}, {args.size} x {args.size} px, jitter and early termination at the service's "
              f"defaults; load {load0:.2f} -> {os.getloadavg()[0]:.2f}, {os.cpu_count()} cores)")
        return 0
    twins = set(map(float, args.twin.split(","))) if args.twin else set()
    print(f"{'d':>6} {'integrator':>10} " + " ".join(f"{'GL vs ref ' + format(r, 'g'):>16}" for r in rv)
          + f" {'twin vs ref':>12} {'GL vs twin':>11} {'chord-free twin':>16}")
    try:
        for dv in map(float, args.distances.split(",")):
            for pre in (False, True):
                plan = build_plan(scene_of({**body, "sample_distance": dv * hmin, "preintegration": pre,
                                            "jitter": False, "format": "npy"}), vol, gl.settings)
                plan = dataclasses.replace(plan, termination=0.0)
                img = gl.frames(vol, plan, 0)[0].astype(np.float64)[rows]
                cells = " ".join(f"{rmse(img, refs[r]):16.3e}" for r in rv)
                extra = ""
                if dv in twins:
                    tw = twin(bv.data, bv.geometry, scene_of(body), dv * hmin, pre)[rows]
                    extra = f" {rmse(tw, refs[rv[0]]):12.3e} {rmse(img, tw):11.2e}"
                    if pre and args.chord_split > 1:
                        tc = twin(bv.data, bv.geometry, scene_of(body), dv * hmin, pre,
                                  args.chord_split)[rows]
                        extra += f" {rmse(tc, refs[rv[0]]):16.3e}"
                print(f"{dv:6g} {'pre-int' if pre else 'trapezoid':>10} {cells}{extra}", flush=True)
    finally:
        gl.close()
    print(f"({args.scene}, {args.size} x {args.size} px, rows {args.rows or 'all'}, RMSE over RGBA, jitter "
          f"and early termination off; load {load0:.2f} -> {os.getloadavg()[0]:.2f}, {os.cpu_count()} cores)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
