"""Frames centred on a corner of llvmpipe's tiles: balanced work for its rasteriser threads.

llvmpipe rasterises in 64x64-pixel tiles, each of its threads taking the next tile, and a ray-cast
frame's work sits where the volume is, mostly around the frame's centre. At 192x192 (3 x 3 tiles) the
centre tile held 45-50 % of an MRI composite's work, at 96x96 (2 x 2 tiles of 64 and 32 pixels) the first
tile most of it: from each tile's measured CPU time the frame took 1.13-1.28x (192x192) and 1.45-1.58x
(96x96) the time of a balanced one on 2 threads (docs/performance.md). Drawn at an offset that puts the
frame's centre on a tile corner (192x192 from (32, 32) in a 224x224 target), the centre's work is split
among four tiles: 1.00 and 1.04-1.07, at the same CPU time per frame. The ray caster marches
`floor(gl_FragCoord) - u_origin` (shaders/raycast.frag), so every pixel's value is the plain frame's, and
only the frame's own rectangle is drawn (the viewport) and read back, or copied to the upscaler's target
with a texelFetch pass (shaders/copy.frag): frames are bit-identical (tests/gl/test_centre.py).

Used on the fragment path on llvmpipe (a GPU schedules its own way; the compute path splits the frame into
work groups). Its larger target and the copy pass are server/render/offscreen.py's FloatTarget and
ScreenPass. Runs on the GL thread only; the renderer owns it.
"""

from __future__ import annotations

import moderngl

from server.render.offscreen import FloatTarget, ScreenPass

TILE = 64  # llvmpipe's rasteriser tile edge, pixels
COPY_UNIT = 12  # texture unit of the centred target, for the copy pass


def tile_origin(n: int) -> int:
    """Where a frame side of n pixels starts so that its centre lies on a tile boundary (0 when it does)."""
    return (TILE - (n // 2) % TILE) % TILE


class TileCentring:
    def __init__(self, ctx: moderngl.Context):
        self.copy_pass = ScreenPass(ctx, "copy.frag", sampler="u_source")  # texelFetch: exact values
        self._target = FloatTarget(ctx)
        self.enabled = "llvmpipe" in str(ctx.info.get("GL_RENDERER", "")).lower()

    @property
    def nbytes(self) -> int:
        return self._target.nbytes

    def origin(self, width: int, height: int) -> tuple[int, int]:
        """The frame's offset in its target on this context ((0, 0): drawn as it is)."""
        return (tile_origin(width), tile_origin(height)) if self.enabled else (0, 0)

    def target(self, width: int, height: int) -> moderngl.Framebuffer:
        """A framebuffer over an RGBA32F texture of this size (kept for the next frame of that size)."""
        return self._target.framebuffer(width, height)

    def copy(self, into: moderngl.Framebuffer, width: int, height: int, origin: tuple[int, int]) -> None:
        """The frame (width x height at `origin` of the target) to (0, 0) of `into`, exactly."""
        self.copy_pass.draw(self._target.attachment, COPY_UNIT, into, width, height, u_from=origin)

    def release(self) -> None:
        self._target.release()
        self.copy_pass.release()
