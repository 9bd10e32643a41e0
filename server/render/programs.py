"""Compiled raycast programs, cached by (stage, sorted defines); every variant is compiled at start-up.

Runs on the GL thread only (moderngl objects never leave server/render/).
"""

from __future__ import annotations

import logging
import time

import moderngl

from server.render.binding import all_variants
from server.render.shaders import ShaderError, ShaderSource, load

log = logging.getLogger("voxcast.gl")

Key = tuple[str, tuple[tuple[str, str | int], ...]]


class ProgramCache:
    def __init__(self, ctx: moderngl.Context):
        self.ctx = ctx
        self._programs: dict[Key, tuple[moderngl.Program, moderngl.VertexArray]] = {}
        self._vertex: ShaderSource = load("raycast.vert")

    @staticmethod
    def key(defines: dict[str, str | int]) -> Key:
        return ("raycast", tuple(sorted(defines.items())))

    def get(self, defines: dict[str, str | int]) -> tuple[moderngl.Program, moderngl.VertexArray]:
        """The program and its (buffer-less) vertex array for these #defines, compiled on first use."""
        key = self.key(defines)
        hit = self._programs.get(key)
        if hit is None:
            frag = load("raycast.frag", defines)
            try:
                prog = self.ctx.program(vertex_shader=self._vertex.text, fragment_shader=frag.text)
            except moderngl.Error as exc:
                text = str(exc)
                log_text = self._vertex.annotate(text) if "vertex" in text.lower() else frag.annotate(text)
                raise ShaderError(f"raycast program {dict(key[1])} failed to build:\n{log_text}") from None
            hit = (prog, self.ctx.vertex_array(prog, []))
            self._programs[key] = hit
        return hit

    def compile_all(self) -> float:
        """Build every variant (so a shader bug fails at boot); returns the seconds it took."""
        t = time.perf_counter()
        for d in all_variants():
            self.get(d)
        dt = time.perf_counter() - t
        log.info("compiled %d raycast programs in %.2f s", len(self._programs), dt)
        return dt

    def __contains__(self, defines: dict[str, str | int]) -> bool:
        return self.key(defines) in self._programs

    def __len__(self) -> int:
        return len(self._programs)

    def release(self) -> None:
        for prog, vao in self._programs.values():
            vao.release()
            prog.release()
        self._programs.clear()
