"""Compiled raycast programs, cached by (stage, sorted defines). The boot set (binding.boot_variants) is
built before the service answers, every other variant a plan can ask for (binding.all_variants) right
after, one at a time between renders (`compile_next`); a variant still unbuilt when a frame needs it is
built then.

One cache per march (binding.MARCHES, the host's VOXCAST_MARCH): "fragment" builds shaders/raycast.vert +
raycast.frag into a program with its buffer-less vertex array, "compute" builds shaders/raycast.comp into a
compute shader (GL 4.3). Both entry points include the same march (shaders/common/march.glsl) with the same
#defines, so a scene compiles the same features on either path.
Runs on the GL thread only (moderngl objects never leave server/render/).
"""

from __future__ import annotations

import logging
import re
import time
from dataclasses import dataclass

import moderngl
import numpy as np

from server.render.binding import Defines, all_variants, boot_variants
from server.render.shaders import ShaderError, ShaderSource, load

log = logging.getLogger("voxcast.gl")

Key = tuple[str, tuple[tuple[str, str | int], ...]]
STAGES = {"fragment": "raycast", "compute": "raycast-compute"}  # march -> the cache key's stage
COMPUTE_VERSION = 430  # compute shaders and image load/store are core in OpenGL 4.3


def gl_version_for(march: str) -> int:
    """The OpenGL version (moderngl's `require`) a context must have for this march: 3.3 core for the
    fragment path, 4.3 for the compute path (asked of EGL, so a driver that would give 3.3 gives 4.3)."""
    return COMPUTE_VERSION if march == "compute" else 330
_LOCAL_SIZE = re.compile(r"layout\s*\(\s*local_size_x\s*=\s*(\d+)\s*,\s*local_size_y\s*=\s*(\d+)\s*\)\s*in")


@dataclass(frozen=True)
class RaycastProgram:
    """One compiled variant: `program` takes the uniforms (either stage: `name in program`,
    `program[name]`); `vao` draws the fragment path's triangle; `groups` is the compute path's work-group
    size (x, y), read from the shader's own layout so the dispatch cannot disagree with it."""

    program: moderngl.Program | moderngl.ComputeShader
    vao: moderngl.VertexArray | None = None
    groups: tuple[int, int] = (1, 1)

    def release(self) -> None:
        if self.vao is not None:
            self.vao.release()
        self.program.release()


class ProgramCache:
    def __init__(self, ctx: moderngl.Context, march: str = "fragment"):
        if march not in STAGES:
            raise ValueError(f"march must be one of {sorted(STAGES)}, not {march!r}")
        if march == "compute" and ctx.version_code < COMPUTE_VERSION:
            raise ShaderError(f"VOXCAST_MARCH=compute needs OpenGL 4.3 (compute shaders); this context is "
                              f"{ctx.info['GL_VERSION']}: use VOXCAST_MARCH=fragment")
        self.ctx = ctx
        self.march = march
        self._programs: dict[Key, RaycastProgram] = {}
        self._vertex: ShaderSource = load("raycast.vert")

    @staticmethod
    def key(defines: dict[str, str | int], march: str = "fragment") -> Key:
        return (STAGES[march], tuple(sorted(defines.items())))

    def get(self, defines: dict[str, str | int]) -> RaycastProgram:
        """The compiled variant for these #defines (this cache's march), compiled on first use."""
        key = self.key(defines, self.march)
        hit = self._programs.get(key)
        if hit is None:
            hit = self._build(defines, key)
            self._programs[key] = hit
        return hit

    def _build(self, defines: dict[str, str | int], key: Key) -> RaycastProgram:
        entry = "raycast.comp" if self.march == "compute" else "raycast.frag"
        src = load(entry, defines)
        try:
            if self.march == "compute":
                m = _LOCAL_SIZE.search(src.text)
                if m is None:
                    raise ShaderError(f"shaders/{entry} declares no layout(local_size_x, local_size_y)")
                groups = (int(m.group(1)), int(m.group(2)))
                return RaycastProgram(self.ctx.compute_shader(src.text), None, groups)
            prog = self.ctx.program(vertex_shader=self._vertex.text, fragment_shader=src.text)
        except moderngl.Error as exc:
            text = str(exc)
            log_text = self._vertex.annotate(text) if "vertex" in text.lower() else src.annotate(text)
            raise ShaderError(f"raycast {self.march} program {dict(key[1])} failed to build:\n"
                              f"{log_text}") from None
        return RaycastProgram(prog, self.ctx.vertex_array(prog, []))

    def light_volume(self, defines: dict[str, str | int]) -> moderngl.ComputeShader:
        """The light-volume build of a shadowed composite's variant (shaders/lightvol.comp: the same march
        code and defines, its main computing T_L per texel), compiled on first use; GL 4.3 (compute)."""
        key = ("lightvol", tuple(sorted(defines.items())))
        hit = self._programs.get(key)
        if hit is None:
            src = load("lightvol.comp", defines)
            try:
                hit = RaycastProgram(self.ctx.compute_shader(src.text))
            except moderngl.Error as exc:
                raise ShaderError(f"light-volume program {defines} failed to build:\n"
                                  f"{src.annotate(str(exc))}") from None
            self._programs[key] = hit
        return hit.program

    @property
    def computes(self) -> bool:
        """Whether this context runs compute shaders (GL 4.3): the light volume needs them."""
        return self.ctx.version_code >= COMPUTE_VERSION

    def compile_all(self, variants: list[Defines] | None = None) -> float:
        """Build these variants (default: the boot set, so a shader bug fails at boot); the
        seconds it took."""
        t = time.perf_counter()
        for d in boot_variants() if variants is None else variants:
            self.get(d)
        dt = time.perf_counter() - t
        log.info("compiled %d raycast %s programs in %.2f s", len(self._programs), self.march, dt)
        return dt

    def pending(self) -> list[Defines]:
        """The variants a plan can ask for that are not built yet."""
        return [d for d in all_variants() if d not in self]

    def compile_next(self, todo: list[Defines]) -> bool:
        """Build the next unbuilt variant of `todo` (popped from its end); whether any is left. A build
        failure is raised (ShaderError naming shaders/<file>:<line>) after dropping that variant."""
        while todo:
            d = todo.pop()
            if d not in self:
                self.get(d)
                return bool(todo)
        return False

    def __contains__(self, defines: dict[str, str | int]) -> bool:
        return self.key(defines, self.march) in self._programs

    def __len__(self) -> int:
        return len(self._programs)

    def release(self) -> None:
        for p in self._programs.values():
            p.release()
        self._programs.clear()


def set_uniforms(prog: moderngl.Program | moderngl.ComputeShader, uniforms: dict) -> None:
    """A binding's uniforms into a compiled program; names the variant compiled out are left alone.
    One dict lookup a name (`get`): moderngl's programs have no `__contains__`, so `name in prog` walked
    every member (~1100 steps a frame, 0.25 ms of the 8x8 frame's GL thread)."""
    for name, value in uniforms.items():
        member = prog.get(name, None)
        if member is None:  # compiled out of this variant
            continue
        if name in ("u_offsets", "u_clip_planes"):  # arrays: written as one block
            member.write(np.asarray(value, dtype=np.float32).tobytes())
        else:
            member.value = value
