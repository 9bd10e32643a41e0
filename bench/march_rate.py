"""Samples per second of the ray march against a bare march on this GL: `python -m bench.march_rate`.

Issue #20 (lever 4) compares voxcast's march with what the driver can do at all. Two measurements, both
512 x 512 frames, median of `repeats` warm frames of the draw + finish, timed by the process's CPU time
divided by the cores (what the frame takes on an idle machine; steady under load):
- the bare march (the figures the platform notes quote: a minimal fragment shader, a 256^3 R8 volume with
  linear filtering, 512 steps a ray along +z through it, no early exit, nothing else): its loop body the
  sum of the samples, or a TF lookup (a 256-entry RGBA32F table) with front-to-back compositing;
- voxcast's own march, the renderer's program for the Colin27 MRI (181 x 217 x 181 R8) with the
  benchmark's camera and TF, composite (unshaded and shaded) and MIP at 1 voxel a step, with the brick
  skipping and early termination OFF and no jitter, so that every sample of every ray is taken and their
  number is exact (sum over the rays of the steps between the box's entry and exit), and also as served
  (skipping and termination on), where the same count is an upper bound on the samples taken.
Prints one line per measurement (M samples/s) and returns them (peer_run prints them beside its tables).
"""

from __future__ import annotations

import dataclasses
import os
import statistics
import sys
import time

import numpy as np

BARE_SIZE, BARE_DIM, BARE_STEPS = 512, 256, 512

BARE_FRAG = """#version 330 core
uniform sampler3D u_vol;
uniform sampler2D u_tf;
uniform float u_step;
out vec4 frag;
void main() {
    vec3 p = vec3(gl_FragCoord.xy / 512.0, 0.5 * u_step);
#if COMPOSITE
    vec3 c = vec3(0.0);
    float T = 1.0;
    for (int k = 0; k < 512; ++k) {
        vec4 s = texture(u_tf, vec2(texture(u_vol, p).r, 0.5));
        float a = s.a * u_step;
        c += T * a * s.rgb;
        T *= 1.0 - a;
        p.z += u_step;
    }
    frag = vec4(c, 1.0 - T);
#else
    float sum = 0.0;
    for (int k = 0; k < 512; ++k) {
        sum += texture(u_vol, p).r;
        p.z += u_step;
    }
    frag = vec4(sum, 0.0, 0.0, 1.0);
#endif
}
"""
VERT = """#version 330 core
void main() {
    vec2 p = vec2(float((gl_VertexID & 1) << 2) - 1.0, float((gl_VertexID & 2) << 1) - 1.0);
    gl_Position = vec4(p, 0.0, 1.0);
}
"""


def _median_ms(fn, repeats: int) -> float:
    """Median over warm frames of the process's CPU time per frame divided by the cores (llvmpipe's
    threads use every core): the wall time the frame takes on an idle machine, and far steadier than
    wall time while other processes share the cores."""
    fn()
    times = []
    cores = os.cpu_count() or 1
    for _ in range(repeats):
        c = time.process_time()
        fn()
        times.append((time.process_time() - c) * 1e3 / cores)
    return statistics.median(times)


def bare_rates(ctx, repeats: int = 3) -> dict[str, float]:
    import moderngl

    rng = np.random.default_rng(0)
    vol = ctx.texture3d((BARE_DIM,) * 3, 1, rng.integers(0, 256, BARE_DIM**3, dtype=np.uint8).tobytes())
    vol.filter = (moderngl.LINEAR, moderngl.LINEAR)
    tf = ctx.texture((256, 1), 4, rng.random((256, 4), dtype=np.float32).tobytes(), dtype="f4")
    tf.filter = (moderngl.LINEAR, moderngl.LINEAR)
    fbo = ctx.framebuffer(color_attachments=[ctx.renderbuffer((BARE_SIZE, BARE_SIZE), 4, dtype="f4")])
    out = {}
    for name, composite in (("bare R8 march, sum", 0), ("bare R8 march, TF + compositing", 1)):
        prog = ctx.program(vertex_shader=VERT,
                           fragment_shader=BARE_FRAG.replace(
                               "#version 330 core", f"#version 330 core\n#define COMPOSITE {composite}"))
        prog["u_step"].value = 1.0 / BARE_STEPS
        if "u_tf" in prog:
            prog["u_tf"].value = 1
        vao = ctx.vertex_array(prog, [])
        vol.use(0)
        tf.use(1)

        def frame(vao=vao):
            fbo.use()
            vao.render(moderngl.TRIANGLES, vertices=3)
            ctx.finish()

        ms = _median_ms(frame, repeats)
        out[name] = BARE_SIZE * BARE_SIZE * BARE_STEPS / (ms / 1e3)
        vao.release()
        prog.release()
    vol.release()
    tf.release()
    fbo.release()
    return out


def exact_samples(plan, vol) -> int:
    """Samples of every ray of the plan's frame from the box's entry to its exit at the plan's step: the
    entry sample plus ceil(length / step) (the march's n), the camera outside the box."""
    from server.core.camera import image_rays

    o, u = image_rays(plan.camera, plan.width, plan.height)
    g = vol.geometry
    oi, di = g.world_to_index(o), u @ np.linalg.inv(g.index_to_world_matrix()[:3, :3]).T
    hi = np.asarray(vol.dims, dtype=np.float64) - 1
    with np.errstate(divide="ignore", invalid="ignore"):
        ta, tb = (0 - oi) / di, (hi - oi) / di
    t0 = np.maximum(np.nanmax(np.minimum(ta, tb), axis=-1), 0)
    t1 = np.nanmin(np.maximum(ta, tb), axis=-1)
    hit = t1 >= t0
    return int(np.sum(np.ceil((t1 - t0)[hit] / plan.sample_distance) + 1))


def voxcast_rates(repeats: int = 3, size: int = 512) -> dict[str, float]:
    from bench.run import GLBench, load_bench
    from bench.scenes import MRI_PATH, scene_of
    from server.render.plan import build_plan

    _, scenes, volumes = load_bench(64, MRI_PATH, "mri_composite,mri_composite_shaded")
    by = {s.name: s for s in scenes}
    mip_tf = {"color": [[0, 0, 0, 0], [255, 1, 1, 1]], "opacity": [[0, 0], [255, 1]]}
    cases = (("composite", by["mri_composite"].scene),
             ("composite shaded", by["mri_composite_shaded"].scene),
             ("MIP", {**by["mri_composite"].scene, "mode": "mip", "transfer_function": mip_tf}))
    vol = volumes["mri_ch2"]
    gl = GLBench()
    out = {}
    try:
        for name, body in cases:
            sc = scene_of({**body, "width": size, "height": size, "sample_distance": 1.0, "jitter": False,
                           "format": "npy"})
            served = build_plan(sc, vol, gl.settings)
            full = dataclasses.replace(served, skip_empty_space=False, termination=0.0)
            n = exact_samples(full, vol)
            for label, plan in ((f"voxcast {name}, every sample", full),
                                (f"voxcast {name}, as served", served)):
                ms = _median_ms(lambda plan=plan: gl.gl.call(lambda ctx: gl.renderer.render(vol, plan)),
                                repeats)
                out[label] = n / (ms / 1e3)
    finally:
        gl.close()
    return out


def march_rates(repeats: int = 3) -> dict[str, float]:
    """Bare march and voxcast's march, M samples/s by name (module docstring)."""
    from server.render.gl_thread import create_context

    ctx = create_context()
    try:
        out = bare_rates(ctx, repeats)
    finally:
        ctx.release()
    out.update(voxcast_rates(repeats))
    return out


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    repeats = int(argv[0]) if argv else 3
    load = os.getloadavg()[0]
    for name, rate in march_rates(repeats).items():
        print(f"{name:45} {rate / 1e6:7.1f} M samples/s")
    print(f"(512x512 frames, median of {repeats} warm frames, CPU time / {os.cpu_count()} cores; load "
          f"{load:.2f} -> {os.getloadavg()[0]:.2f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
