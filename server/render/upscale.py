"""GPU upscaling of interactive frames: the ray caster draws into a low-resolution float texture, one
textured pass (shaders/upscale.frag) resamples it bilinearly into the full-size framebuffer, and only that
is read back. ~35 ms of NumPy bilinear resampling per 512^2 frame on a 2-core llvmpipe host becomes a
pass of a few milliseconds. Runs on the GL thread only; the renderer owns it.
"""

from __future__ import annotations

import moderngl

from server.render.shaders import ShaderError, load

UPSCALE_UNIT = 7  # texture unit of the low-resolution frame


class Upscaler:
    def __init__(self, ctx: moderngl.Context):
        self.ctx = ctx
        vert, frag = load("raycast.vert"), load("upscale.frag")
        try:
            self.program = ctx.program(vertex_shader=vert.text, fragment_shader=frag.text)
        except moderngl.Error as exc:
            raise ShaderError(f"upscale program failed to build:\n{frag.annotate(str(exc))}") from None
        self.vao = ctx.vertex_array(self.program, [])
        self._target: tuple[tuple[int, int], moderngl.Texture, moderngl.Framebuffer] | None = None

    @property
    def nbytes(self) -> int:
        return self._target[0][0] * self._target[0][1] * 16 if self._target else 0

    def low_res_target(self, width: int, height: int) -> moderngl.Framebuffer:
        """A framebuffer over an RGBA32F texture of this size (kept for the next frame of that size)."""
        if self._target is None or self._target[0] != (width, height):
            tex = self.ctx.texture((width, height), 4, dtype="f4")
            tex.filter = (moderngl.LINEAR, moderngl.LINEAR)
            tex.repeat_x = tex.repeat_y = False
            fbo = self.ctx.framebuffer(color_attachments=[tex])
            fbo.use()
            old, self._target = self._target, ((width, height), tex, fbo)
            if old:  # made the new one first: see Renderer._framebuffer
                old[2].release()
                old[1].release()
        return self._target[2]

    def low_res_texture(self) -> moderngl.Texture:
        """The texture of the last low_res_target (the refine pass reads it)."""
        return self._target[1]

    def draw(self, into: moderngl.Framebuffer, width: int, height: int) -> None:
        """Resample the low-resolution target into `into` (width x height)."""
        self._target[1].use(location=UPSCALE_UNIT)
        self.program["u_frame"].value = UPSCALE_UNIT
        self.program["u_out"].value = (float(width), float(height))
        into.use()
        into.viewport = (0, 0, width, height)
        self.vao.render(moderngl.TRIANGLES, vertices=3)

    def release(self) -> None:
        if self._target:
            self._target[2].release()
            self._target[1].release()
            self._target = None
        self.vao.release()
        self.program.release()
