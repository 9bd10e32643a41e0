"""GPU upscaling of interactive frames: the ray caster draws into a low-resolution float texture, one
textured pass (shaders/upscale.frag) resamples it bilinearly into the full-size framebuffer, and only that
is read back. ~35 ms of NumPy bilinear resampling per 512^2 frame on a 2-core llvmpipe host becomes a
pass of a few milliseconds. The low-resolution target and the pass are server/render/offscreen.py's
FloatTarget and ScreenPass. Runs on the GL thread only; the renderer owns it.
"""

from __future__ import annotations

import moderngl

from server.render.offscreen import FloatTarget, ScreenPass

UPSCALE_UNIT = 7  # texture unit of the low-resolution frame


class Upscaler:
    def __init__(self, ctx: moderngl.Context):
        self.upscale_pass = ScreenPass(ctx, "upscale.frag", sampler="u_frame")
        self._target = FloatTarget(ctx, filter=moderngl.LINEAR)  # bilinear, clamped to the edges

    @property
    def nbytes(self) -> int:
        return self._target.nbytes

    def low_res_target(self, width: int, height: int) -> moderngl.Framebuffer:
        """A framebuffer over an RGBA32F texture of this size (kept for the next frame of that size)."""
        return self._target.framebuffer(width, height)

    def low_res_texture(self) -> moderngl.Texture:
        """The texture of the last low_res_target (the refine pass reads it)."""
        return self._target.attachment

    def draw(self, into: moderngl.Framebuffer, width: int, height: int) -> None:
        """Resample the low-resolution target into `into` (width x height)."""
        self.upscale_pass.draw(self._target.attachment, UPSCALE_UNIT, into, width, height,
                               u_out=(float(width), float(height)))

    def release(self) -> None:
        self._target.release()
        self.upscale_pass.release()
