"""Interleaved A/B of shader trees on the bench scenes' frames, hits and misses:
`python -m bench.shader_ab TREE [TREE ...] [--scenes ct_mip,...] [--sizes 192,512] [--kinds miss,goal]`.

Each TREE is a shaders/ folder (this checkout's is `shaders`; an older one: `git archive <rev> shaders |
tar -x -C /tmp/old`, then /tmp/old/shaders); one renderer per tree on one GL thread, their frames taken in
turn (A B A B ...) so that all see the same load. Per (scene, size, kind): the median process CPU ms per
frame of each tree (llvmpipe's threads included), its ratio to the first tree's, and the largest pixel
difference from the first tree's frame. Kinds:
  goal   the still frame at the step that reaches VTK GPU's error (bench.inner_loop.GOAL_POINTS; the other
         scenes at 1 voxel, shaded composites at 2)
  d1000  a step of 1000 voxels: every ray takes its entry and exit sample (what a ray costs besides its
         samples)
  miss   the camera turned away from the volume: every ray misses (what a pixel costs that shows nothing)
"""

from __future__ import annotations

import argparse
import copy
import statistics
from pathlib import Path

import numpy as np

from bench.inner_loop import GOAL_POINTS, ShaderRoot
from bench.run import GLBench, load_bench
from bench.scenes import MRI_PATH, scene_of
from server.render.plan import build_plan
from server.render.shaders import SHADER_DIR

GOAL_VOXELS = {**dict(GOAL_POINTS), "mri_composite_shaded": 2.0, "ct_composite_shaded": 2.0}


def scene_for(bs, size: int, kind: str, voxel: float) -> dict:
    sc = {**bs.scene, "width": size, "height": size, "format": "npy",
          "sample_distance": (1000.0 if kind in ("miss", "d1000") else GOAL_VOXELS.get(bs.name, 1.0)) * voxel}
    if kind == "miss":  # look the other way: the target mirrored through the eye
        cam = copy.deepcopy(sc["camera"])
        cam["target"] = [2 * p - t for p, t in zip(cam["position"], cam["target"])]
        sc["camera"] = cam
    return sc


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("trees", nargs="*", type=Path, help="shader folders (default: this checkout's)")
    ap.add_argument("--scenes", default="ct_composite,ct_mip,mri_composite")
    ap.add_argument("--sizes", default="192,512")
    ap.add_argument("--kinds", default="miss,goal")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--ct-size", type=int, default=256)
    args = ap.parse_args(argv)
    from server.render.renderer import Renderer

    trees = [t.resolve() for t in args.trees] or [SHADER_DIR]
    roots = ShaderRoot()
    _, scenes, volumes = load_bench(args.ct_size, MRI_PATH, args.scenes)
    gl = GLBench()
    renderers = []
    try:
        for tree in trees:
            roots.root = tree
            renderers.append(gl.gl.call(lambda ctx: Renderer(ctx, gl.settings), timeout=900))
        roots.root = SHADER_DIR
        print(f"{'scene':20} {'size':>4} {'kind':6} cpu ms per tree; ratio to the first; max |diff| from it")
        for bs in scenes:
            vol = volumes[bs.volume]
            for size in (int(s) for s in args.sizes.split(",")):
                for kind in args.kinds.split(","):
                    plan = build_plan(scene_of(scene_for(bs, size, kind, min(vol.geometry.spacing))), vol,
                                      gl.settings)
                    images, cpu = gl.cpu_interleaved([(r, vol, plan) for r in renderers], args.repeats)
                    med = [statistics.median(c) for c in cpu]
                    print(f"{bs.name:20} {size:4} {kind:6} " + " ".join(f"{m:8.2f}" for m in med)
                          + "  ratio " + " ".join(f"{m / med[0]:.3f}" for m in med[1:])
                          + "  diff " + " ".join(f"{float(np.abs(im - images[0]).max()):.1e}"
                                                 for im in images[1:]), flush=True)
    finally:
        for r in renderers:
            gl.gl.call(lambda ctx, r=r: r.release())
        gl.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
