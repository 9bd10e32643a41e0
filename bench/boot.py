"""voxcast-bench-boot: what building the shader variants costs at start-up, and a v2 scene's first frame.

Runs with Mesa's shader cache off (MESA_SHADER_CACHE_DISABLE, set before the GL context exists), as a
fresh pod starts (the chart's cache lives in /tmp). Prints and writes results.json:
- boot: the Renderer's construction, which builds the boot set (binding.boot_variants);
- rest: building every other variant a plan can ask for (binding.all_variants) as the service does right
  after boot (GLThread.idle: one build after each 20 ms without a job), with the longest stall and the
  tick rate of a thread ticking every millisecond meanwhile (a build holds the GIL); boot + rest's CPU is
  what building all at boot would take;
- the first frame of a v2 scene (clip + labels + shading, 32x32) whose program is NOT yet built (built on
  first use: link, then llvmpipe's JIT at the first draw) against one whose program is built (JIT only),
  both after the volumes' textures are up, and a warm frame. Each figure is wall seconds (and the process's
  CPU seconds), with the load average.

    python -m bench.boot [--out bench-boot]
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import tempfile
import threading
import time
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="voxcast-bench-boot", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=Path("bench-boot"))
    args = p.parse_args(argv)
    os.environ["MESA_SHADER_CACHE_DISABLE"] = "true"  # before the first context: every build is cold

    import numpy as np

    from bench.scenes import scene_of
    from server.config import Settings
    from server.render.binding import all_variants, bind, boot_variants
    from server.render.gl_thread import GLThread
    from server.render.plan import build_plan
    from server.render.renderer import Renderer
    from server.volumes.model import Geometry, Volume

    settings = Settings(data_dir=Path(tempfile.mkdtemp(prefix="voxcast-bench-")), demo_volume=False)
    load_before = os.getloadavg()[0]
    gl = GLThread(queue_size=4, device_index=settings.gl_device)
    gl.start()

    def timed(fn):
        def run(ctx):
            w, c = time.perf_counter(), time.process_time()
            out = fn(ctx)
            return out, time.perf_counter() - w, time.process_time() - c
        return gl.call(run, timeout=3600)

    r, boot_s, boot_cpu = timed(lambda ctx: Renderer(ctx, settings))
    n_boot = len(r.programs)
    z, y, x = np.mgrid[0:24, 0:24, 0:24]
    data = np.exp(-((x - 12.0) ** 2 + (y - 11.0) ** 2 + (z - 12.5) ** 2) / 40.0).astype(np.float32)
    vol = Volume("boot-vol", "blob", data, Geometry())
    lab = Volume("boot-labels", "labels", (x > 12).astype(np.uint8), Geometry())
    cam = {"position": [60, -40, 30], "target": [12, 12, 12], "up": [0, 0, 1]}
    tf = {"color": [[0, 1, 0.8, 0.6]], "opacity": [[0.2, 0], [1, 0.8]]}

    def v2_scene(normal, **extra):
        return scene_of({"width": 32, "height": 32, "camera": cam, "transfer_function": tf, "shading": {},
                         "clip_planes": [{"point": [12, 12, 12], "normal": normal}],
                         "labels": {"volume_id": lab.id, "segments": [{"label": 1, "color": [1, 0, 0],
                                                                       "opacity": 0.4}]}, **extra})

    def program_of(plan):  # the exact defines the frame will run (the binding may add the corner texture)
        return gl.call(lambda ctx: bind(plan, vol, r.textures, r._table_texture).defines)

    # the volume's and the label volume's textures and grids first (a boot variant, and labels in MIP), so
    # the two first frames below differ only in whether their program was built
    for warm_up in (scene_of({"width": 32, "height": 32, "camera": cam, "transfer_function": tf}),
                    scene_of({"width": 32, "height": 32, "camera": cam, "transfer_function": tf,
                              "mode": "mip",
                              "labels": {"volume_id": lab.id, "segments": [{"label": 1, "opacity": 0.4}]}})):
        p = build_plan(warm_up, vol, settings, lab if warm_up.labels is not None else None)
        gl.call(lambda ctx, p=p: r.draw(vol, p))
    unbuilt = build_plan(v2_scene([1, 0, 0]), vol, settings, lab)
    assert program_of(unbuilt) not in r.programs
    _, first_unbuilt, first_unbuilt_cpu = timed(lambda ctx: r.draw(vol, unbuilt))
    # another program (gradient opacity added), built as the service does after boot, then drawn first
    built = build_plan(v2_scene([0, 1, 0], gradient_opacity=[[0, 1]]), vol, settings, lab)
    defines = program_of(built)
    assert defines not in r.programs
    gl.call(lambda ctx: r.programs.get(defines))
    _, first_built, first_built_cpu = timed(lambda ctx: r.draw(vol, built))
    _, warm, warm_cpu = timed(lambda ctx: r.draw(vol, built))
    # the rest as the service builds them: GLThread.idle, while another thread ticks every millisecond (a
    # build holds the GIL in the driver: the longest gap between ticks is what the event loop may wait)
    n_rest = len(r.programs.pending())
    r._unbuilt = r.programs.pending()
    ticks: list[float] = []
    stop = threading.Event()

    def spin():
        while not stop.is_set():
            ticks.append(time.perf_counter())
            time.sleep(0.001)

    spinner = threading.Thread(target=spin)
    w, c = time.perf_counter(), time.process_time()
    spinner.start()
    gl.idle = r.compile_next
    gl.call(lambda ctx: None)  # wakes the GL thread from its wait for a job: it then sees the idle work
    while gl.idle is not None:
        time.sleep(0.05)
    rest_s, rest_cpu = time.perf_counter() - w, time.process_time() - c
    stop.set()
    spinner.join()
    stamps = [w, *ticks, w + rest_s]
    longest_stall = max(b - a for a, b in itertools.pairwise(stamps))
    gl.call(lambda ctx: r.release())
    gl.stop()
    load_after = os.getloadavg()[0]
    res = {
        "boot_variants": n_boot, "boot_s": boot_s, "boot_cpu_s": boot_cpu,
        "rest_variants": n_rest, "rest_s": rest_s, "rest_cpu_s": rest_cpu,
        "rest_longest_stall_ms": longest_stall * 1e3, "rest_ticks_per_s": len(ticks) / rest_s,
        "all_at_boot_cpu_s": boot_cpu + rest_cpu, "all_variants": len(all_variants()),
        "boot_set": len(boot_variants()),
        "first_frame_unbuilt_s": first_unbuilt, "first_frame_unbuilt_cpu_s": first_unbuilt_cpu,
        "first_frame_built_s": first_built, "first_frame_built_cpu_s": first_built_cpu,
        "warm_frame_s": warm, "warm_frame_cpu_s": warm_cpu,
        "load_before": load_before, "load_after": load_after, "cpus": os.cpu_count(),
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "results.json").write_text(json.dumps(res, indent=1))
    for k, v in res.items():
        print(f"{k:28s} {v:.3f}" if isinstance(v, float) else f"{k:28s} {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
