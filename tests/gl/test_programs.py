"""Shader loading and program caching: #include with #line markers, errors naming file:line, the variant
set compiled at start-up, each variant holding only its mode's code; the texture cache's lifetimes."""

import time

import moderngl
import numpy as np
import pytest

from server.errors import VolumeTooLarge
from server.render.binding import all_variants, boot_variants, variant, variant_name
from server.render.gl_thread import GLThread
from server.render.plan import build_plan
from server.render.programs import ProgramCache
from server.render.renderer import Renderer
from server.render.shaders import ShaderError, load
from tests.gl.helpers import scene, volume


def test_compile_error_names_the_included_file_and_line(gl, tmp_path):
    (tmp_path / "lib").mkdir()
    (tmp_path / "lib" / "good.glsl").write_text("float good() { return 1.0; }\n")
    (tmp_path / "lib" / "bad.glsl").write_text("// a comment\n\nfloat bad() { return undefined_name; }\n")
    (tmp_path / "main.frag").write_text(
        '#version 330 core\n#include "lib/good.glsl"\n#include "lib/bad.glsl"\nout vec4 c;\n'
        "void main() { c = vec4(good() + bad()); }\n"
    )
    src = load("main.frag", {"FOO": 1}, root=tmp_path)
    assert src.text.splitlines()[:2] == ["#version 330 core", "#define FOO 1"]
    vert = load("raycast.vert")

    def build(ctx):
        try:
            ctx.program(vertex_shader=vert.text, fragment_shader=src.text)
        except moderngl.Error as exc:
            return src.annotate(str(exc))
        return "compiled?!"

    msg = gl.call(build)
    assert "shaders/lib/bad.glsl:3" in msg, msg


def test_include_rules(tmp_path):
    (tmp_path / "a.glsl").write_text("#version 330 core\n")
    (tmp_path / "main.frag").write_text('#version 330 core\n#include "a.glsl"\n')
    with pytest.raises(ShaderError, match="must not declare #version"):
        load("main.frag", root=tmp_path)
    (tmp_path / "x.frag").write_text("void main() {}\n")
    with pytest.raises(ShaderError, match="must start with #version"):
        load("x.frag", root=tmp_path)
    (tmp_path / "y.frag").write_text('#version 330 core\n#include "../etc/passwd"\n')
    with pytest.raises(ShaderError, match="leaves"):
        load("y.frag", root=tmp_path)


def test_the_boot_set_is_compiled_at_start_and_cached(renderer):
    assert len(boot_variants()) == 43  # 20, 6 + 3 pre-integrated composites, 2 isosurfaces with exact values
    # (8-bit data), the corner-texture twins of 6 shaded, 3 unshaded trapezoidal linear and 3 exact-valued
    # pre-integrated composites: every scene without v2 fields
    assert all(d in renderer.programs for d in boot_variants())  # all built when the renderer started
    d = variant("mip", "emission", "nearest", True)  # fields that do not apply are normalised away
    assert d == variant("mip", "absorption", "nearest", False)
    key = ProgramCache.key(d)
    assert key == ("raycast", tuple(sorted(d.items())))
    assert ProgramCache.key(d, "compute") == ("raycast-compute", key[1])  # the same defines, another stage


def test_the_compute_march_needs_gl_4_3():
    class OldContext:  # what ProgramCache reads of a context before it builds anything
        version_code = 330
        info = {"GL_VERSION": "3.3 (Core Profile) Mesa"}

    with pytest.raises(ShaderError, match=r"VOXCAST_MARCH=compute needs OpenGL 4\.3.*3\.3 \(Core Profile\)"):
        ProgramCache(OldContext(), "compute")
    with pytest.raises(ValueError, match="march must be one of"):
        ProgramCache(OldContext(), "vulkan")


def test_compute_programs_are_cached_with_the_shaders_work_group(gl, compute_renderer):
    d = variant("composite", "emission_absorption", "linear", True)
    p = gl.call(lambda ctx: compute_renderer.programs.get(d))
    assert isinstance(p.program, moderngl.ComputeShader) and p.vao is None and p.groups == (8, 8)
    assert gl.call(lambda ctx: compute_renderer.programs.get(d)) is p and d in compute_renderer.programs


def test_every_variant_builds_after_boot_between_renders(gl_settings):
    """The service's start-up: the boot set before the first job, then every other variant a plan can ask
    for (784 in all) on the GL thread whenever no job waits, a render meanwhile waiting for one build at
    most. A shader bug in any of them fails here (the variant is missing at the end, its error logged)."""
    assert len(all_variants()) == 784

    def setup(ctx):
        r = Renderer(ctx, gl_settings)
        thread.idle = r.compile_next
        return r

    thread = GLThread(queue_size=4, device_index=gl_settings.gl_device, setup=setup,
                      teardown=lambda r: r.release())
    thread.start()
    try:
        r = thread.state
        vol = volume(np.ones((9, 9, 9), np.float32))
        sc = scene(width=8, height=8,
                   camera={"position": [30, -20, 10], "target": [4, 4, 4], "up": [0, 0, 1]},
                   transfer_function={"color": [[0, 1, 1, 1]], "opacity": [[0, 0.2]]},
                   clip_planes=[{"point": [4, 4, 4], "normal": [1, 0, 0]}])
        image, _ = thread.call(lambda ctx: r.render(vol, build_plan(sc, vol, gl_settings)), timeout=120)
        assert image[..., 3].max() > 0.1
        deadline = time.monotonic() + 900
        while thread.idle is not None and time.monotonic() < deadline:
            time.sleep(0.2)
        missing = [variant_name(d) for d in all_variants() if d not in r.programs]
        assert not missing, missing
        assert r.programs_pending == 0
    finally:
        thread.stop()


def test_variants_hold_only_their_mode(gl, renderer):
    def active(defines):
        prog = renderer.programs.get(defines).program
        return {name for name in prog}

    plain = gl.call(lambda ctx: active(variant("composite", "emission_absorption", "linear", False)))
    shaded = gl.call(lambda ctx: active(variant("composite", "emission_absorption", "linear", True)))
    mip = gl.call(lambda ctx: active(variant("mip", "emission_absorption", "linear", False)))
    assert "u_gradient_to_world" not in plain and "u_gradient_to_world" in shaded  # no gradient code
    assert "u_unit_distance" in plain and "u_unit_distance" not in mip  # a MIP does no compositing


def test_texture_budget_evicts_least_recently_used_and_release(gl, gl_settings):
    small = gl_settings.model_copy(update={"gpu_budget_bytes": 3 * 16**3 * 4})  # three float32 16^3 volumes
    vols = [volume(np.full((16, 16, 16), i, np.float32)) for i in range(4)]

    def run(ctx):
        r = Renderer(ctx, small, compile_all=False)
        try:
            for v in vols[:3]:
                r.textures.get(v)
            r.textures.get(vols[0])  # touch: vols[1] is now the least recently used
            r.textures.get(vols[3])
            state = [v.id in r.textures for v in vols], r.textures.bytes_used
            r.schedule_release(vols[3].id)
            r.release_pending()
            after = vols[3].id in r.textures
            try:
                r.textures.get(volume(np.zeros((32, 32, 32), np.float32)))
                too_big = None
            except VolumeTooLarge as exc:
                too_big = str(exc)
            return state, after, too_big
        finally:
            r.release()

    (present, used), after, too_big = gl.call(run)
    assert present == [True, False, True, True] and used == 3 * 16**3 * 4
    assert not after
    assert too_big and "VOXCAST_GPU_BUDGET_BYTES" in too_big


def test_integer_data_is_not_copied_to_float(gl, renderer):
    vol = volume(np.arange(16**3, dtype=np.uint16).reshape(16, 16, 16))
    tex = gl.call(lambda ctx: renderer.textures.get(vol))
    assert tex.texture.dtype == "nu2" and tex.nbytes == vol.data.nbytes  # R16, 2 bytes a sample
    gl.call(lambda ctx: renderer.textures.release(vol.id))


def test_expression_errors_in_includes_name_their_file_too(gl, tmp_path):
    # Mesa reports expression-level errors with source-string 0 whatever #line said; the loader's line
    # numbering still names the file
    (tmp_path / "inc.glsl").write_text("\n\nfloat f(vec3 p) { return p * undeclared_thing; }\n")
    (tmp_path / "main.frag").write_text(
        '#version 330 core\n#include "inc.glsl"\nout vec4 c;\nvoid main() { c = vec4(f(vec3(1))); }\n'
    )
    src = load("main.frag", root=tmp_path)
    vert = load("raycast.vert")

    def build(ctx):
        try:
            ctx.program(vertex_shader=vert.text, fragment_shader=src.text)
        except moderngl.Error as exc:
            return str(exc), src.annotate(str(exc))
        return "", "compiled?!"

    raw, msg = gl.call(build)
    assert "undeclared_thing" in msg
    for line in msg.splitlines():
        if "error" in line and "undeclared_thing" in line:
            assert line.startswith("shaders/inc.glsl:3"), (line, raw)
