"""Offscreen passes: the float targets the renderer draws into, and a fragment pass over a whole target.

The renderer's output framebuffer, the upscaler's low-resolution frame (upscale.py) and the tile
centring's larger target (centre.py) are each one RGBA32F colour attachment kept for the next frame of
the same size and remade when the size changes (`FloatTarget`); the upscale and the centring's copy are
each one fragment shader drawn as one triangle over a viewport, reading one texture (`ScreenPass`). Both
are here once, so a size change, a release or a shader error is handled in one way everywhere. Runs on
the GL thread only; its owners release what they made.
"""

from __future__ import annotations

import moderngl

from server.render.shaders import ShaderError, load

BYTES_PER_PIXEL = 16  # RGBA32F


class FloatTarget:
    """A framebuffer over one RGBA32F attachment of the last size asked for (kept while the size stays).

    `texture=True` makes the attachment a texture (a later pass samples it, or a compute shader stores
    into it) with the given filter, clamped to its edges; `texture=False` a renderbuffer (only read back).
    """

    def __init__(self, ctx: moderngl.Context, texture: bool = True, filter: int = moderngl.NEAREST):
        self.ctx, self.texture, self.filter = ctx, texture, filter
        self._made: tuple[tuple[int, int], moderngl.Texture | moderngl.Renderbuffer,
                          moderngl.Framebuffer] | None = None

    @property
    def nbytes(self) -> int:
        return self._made[0][0] * self._made[0][1] * BYTES_PER_PIXEL if self._made else 0

    @property
    def attachment(self) -> moderngl.Texture | moderngl.Renderbuffer:
        """The colour attachment of the last `framebuffer` (a later pass reads it)."""
        return self._made[1]

    def framebuffer(self, width: int, height: int) -> moderngl.Framebuffer:
        if self._made is None or self._made[0] != (width, height):
            if self.texture:
                colour = self.ctx.texture((width, height), 4, dtype="f4")
                colour.filter = (self.filter, self.filter)
                colour.repeat_x = colour.repeat_y = False
            else:
                colour = self.ctx.renderbuffer((width, height), 4, dtype="f4")
            fbo = self.ctx.framebuffer(color_attachments=[colour])
            # made the new one before releasing the old: moderngl rebinds the previously bound framebuffer
            # after creating one, and rebinding a released one is GL_INVALID_OPERATION
            fbo.use()
            old, self._made = self._made, ((width, height), colour, fbo)
            if old:
                old[2].release()
                old[1].release()
        return self._made[2]

    def release(self) -> None:
        if self._made:
            self._made[2].release()
            self._made[1].release()
            self._made = None


class ScreenPass:
    """One fragment shader (shaders/`fragment`) drawn over a viewport by raycast.vert's one triangle,
    sampling one texture; built at construction, so a shader error fails the boot, naming file:line."""

    def __init__(self, ctx: moderngl.Context, fragment: str, sampler: str):
        vert, frag = load("raycast.vert"), load(fragment)
        try:
            self.program = ctx.program(vertex_shader=vert.text, fragment_shader=frag.text)
        except moderngl.Error as exc:
            raise ShaderError(f"{fragment} failed to build:\n{frag.annotate(str(exc))}") from None
        self.vao = ctx.vertex_array(self.program, [])
        self.sampler = sampler

    def draw(self, source: moderngl.Texture, unit: int, into: moderngl.Framebuffer, width: int, height: int,
             **uniforms) -> None:
        """Draw the pass over (0, 0, width, height) of `into`, `source` on texture unit `unit`."""
        source.use(location=unit)
        self.program[self.sampler].value = unit
        for name, value in uniforms.items():
            self.program[name].value = value
        into.use()
        into.viewport = (0, 0, width, height)
        self.vao.render(moderngl.TRIANGLES, vertices=3)

    def release(self) -> None:
        self.vao.release()
        self.program.release()
