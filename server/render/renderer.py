"""The renderer: owns every GL object (programs, volume textures, TF textures, the float framebuffer).

Created ON the GL thread as its per-context state (`GLThread(**renderer_hooks(settings))`; the live one
is `gl.state`) and only ever used there. A frame
renders into an RGBA32F framebuffer and is read back as float32 (H, W, 4) with row 0 at the TOP (GL's
rows run bottom-up, so the read-back is flipped); quantising and encoding happen elsewhere, off this
thread. Everything about the scene was decided in plan.py; this module only binds and draws.
"""

from __future__ import annotations

import logging
import time
from collections import OrderedDict

import moderngl
import numpy as np

from server.config import Settings
from server.render.bricks import BRICK, skip_every
from server.render.plan import RenderPlan
from server.render.programs import ProgramCache
from server.render.shaders import corners_variant
from server.render.sync import gil_free_finish
from server.render.textures import TextureCache
from server.render.upscale import Upscaler
from server.volumes.model import Volume

log = logging.getLogger("voxcast.gl")

TF_TEXTURES_KEPT = 16
PREINT_UNIT = 2  # the pre-integrated TF table (composite with PREINTEGRATION)
BRICK_OCCUPANCY_UNIT = 4
BRICK_RANGE_UNIT = 5
CORNERS_UNIT = 3  # the corner texture (shaded composite, GRADIENT_CORNERS)


class Renderer:
    def __init__(self, ctx: moderngl.Context, settings: Settings, compile_all: bool = True):
        self.ctx = ctx
        self.settings = settings
        self.programs = ProgramCache(ctx)
        self.textures = TextureCache(ctx, settings.gpu_budget_bytes)
        self._tf: OrderedDict[str, moderngl.Texture] = OrderedDict()
        self._fbo: tuple[tuple[int, int], moderngl.Renderbuffer, moderngl.Framebuffer] | None = None
        self._finish = gil_free_finish()
        self.upscaler = Upscaler(ctx)  # interactive quality (built at start: a shader bug fails the boot)
        self.compile_seconds = self.programs.compile_all() if compile_all else 0.0

    @property
    def gpu_bytes(self) -> int:
        """GPU memory held: volume textures (with their brick grids and corner textures), TF tables and the
        frame buffer."""
        tf = sum(t.width * t.height * 16 for t in self._tf.values())
        fbo = self._fbo[0][0] * self._fbo[0][1] * 16 if self._fbo else 0
        return self.textures.bytes_used + tf + fbo + self.upscaler.nbytes

    # -- lifetimes ----------------------------------------------------------------------------------
    def schedule_release(self, volume_id: str) -> None:
        """Thread-safe (the store's delete hook): the texture goes at the GL thread's next chance."""
        self.textures.schedule_release(volume_id)

    def release_pending(self, _ctx=None) -> None:
        self.textures.drain_releases()

    def release(self) -> None:
        self.textures.release_all()
        for t in self._tf.values():
            t.release()
        self._tf.clear()
        if self._fbo:
            self._fbo[2].release()
            self._fbo[1].release()
            self._fbo = None
        self.upscaler.release()
        self.programs.release()

    # -- pieces -------------------------------------------------------------------------------------
    def _table_texture(self, key: str, table: np.ndarray) -> moderngl.Texture:
        """A TF table as a float texture, cached by key (least recently used out first): the 1D lookup
        table (N, 4) as N x 1, the pre-integrated table (N, N, 4) as N x N (rows = back value)."""
        tex = self._tf.get(key)
        if tex is None:
            rgba = np.ascontiguousarray(table, dtype=np.float32)
            size = (rgba.shape[1], rgba.shape[0]) if rgba.ndim == 3 else (rgba.shape[0], 1)
            tex = self.ctx.texture(size, 4, data=rgba, dtype="f4")
            tex.filter = (moderngl.LINEAR, moderngl.LINEAR)
            tex.repeat_x = tex.repeat_y = False
            self._tf[key] = tex
            while len(self._tf) > TF_TEXTURES_KEPT:
                self._tf.popitem(last=False)[1].release()
        else:
            self._tf.move_to_end(key)
        return tex

    def _bind_bricks(self, volume: Volume, plan: RenderPlan, prog: moderngl.Program) -> dict:
        """Bind the brick grids the variant samples (empty-space skipping) and return their uniforms; none
        when the variant has no skipping (average, or compiled with SKIP 0). Units 4 and 5 (0-3 are the
        volume, TF and pre-integration tables and the corner texture)."""
        if "u_brick_size" not in prog:
            return {}
        bricks = self.textures.bricks(volume)
        box = bricks.domain_box()  # MIP / MinIP: what can be skipped depends on the ray
        if "u_brick_occupancy" in prog:
            grid = bricks.occupancy_texture(plan.tf_key, plan.tf_table, plan.tf_opacity)
            grid.use(location=BRICK_OCCUPANCY_UNIT)
            box = bricks.occupancy_box(plan.tf_key)
        if "u_brick_range" in prog:
            bricks.range_texture.use(location=BRICK_RANGE_UNIT)
        if plan.defines.get("MODE") == "MODE_ISOSURFACE":
            box = bricks.iso_box(plan.uniforms["u_iso_value"])
        return {
            "u_visible_lo": box[0],
            "u_visible_hi": box[1],
            "u_brick_occupancy": BRICK_OCCUPANCY_UNIT,
            "u_brick_range": BRICK_RANGE_UNIT,
            "u_brick_dims": tuple(float(b) for b in bricks.dims),
            "u_brick_size": float(BRICK),
            "u_skip_every": skip_every(volume, plan.sample_distance, str(plan.defines.get("MODE"))),
            "u_brick_margin": bricks.margin,
        }

    def _framebuffer(self, width: int, height: int) -> moderngl.Framebuffer:
        if self._fbo is None or self._fbo[0] != (width, height):
            # make the new one before releasing the old: moderngl rebinds the previously bound framebuffer
            # after creating one, and rebinding a released one is GL_INVALID_OPERATION
            rb = self.ctx.renderbuffer((width, height), 4, dtype="f4")
            fbo = self.ctx.framebuffer(color_attachments=[rb])
            fbo.use()
            old, self._fbo = self._fbo, ((width, height), rb, fbo)
            if old:
                old[2].release()
                old[1].release()
        return self._fbo[2]

    # -- a frame ------------------------------------------------------------------------------------
    def render(self, volume: Volume, plan: RenderPlan) -> tuple[np.ndarray, float]:
        """Draw one frame; returns (float32 (H, W, 4) linear RGB + alpha, row 0 at the top; milliseconds)."""
        t0 = time.perf_counter()
        vol = self.textures.get(volume)
        defines, corners = plan.defines, None
        twin = corners_variant(defines, volume.data.dtype.itemsize)
        if twin is not None and (corners := self.textures.corners(volume)) is not None:
            defines = twin  # a cell's 8 samples in 2 fetches (shaders.corners_variant)
        prog, vao = self.programs.get(defines)
        tf = self._table_texture(plan.tf_key, plan.tf_table.rgba)
        out_w, out_h = plan.output_size or (plan.width, plan.height)
        upscaled = (out_w, out_h) != (plan.width, plan.height)
        out = self._framebuffer(out_w, out_h)
        fbo = self.upscaler.low_res_target(plan.width, plan.height) if upscaled else out

        vol.texture.use(location=0)
        tf.use(location=1)
        if plan.preint_key is not None:
            self._table_texture(plan.preint_key, plan.preint_table.rgba).use(location=PREINT_UNIT)
        if corners is not None:
            corners.use(location=CORNERS_UNIT)
        uniforms = dict(
            plan.uniforms,
            **self._bind_bricks(volume, plan, prog),
            u_value_affine=vol.value_affine,
            u_volume=0,
            u_tf=1,
            u_preint=PREINT_UNIT,
            u_corners=CORNERS_UNIT,
            u_gradient_scale=vol.value_affine[0] * plan.uniforms["u_value_norm"],
        )
        for name, value in uniforms.items():
            if name not in prog:  # compiled out of this variant
                continue
            if name == "u_offsets":
                prog[name].write(np.asarray(value, dtype=np.float32).tobytes())
            else:
                prog[name].value = value
        fbo.use()
        fbo.viewport = (0, 0, plan.width, plan.height)
        self.ctx.disable(moderngl.BLEND | moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        vao.render(moderngl.TRIANGLES, vertices=3)
        if upscaled:  # resolution scale < 1: resample on the GPU, read back only the full-size frame
            self.upscaler.draw(out, out_w, out_h)
        self._finish()  # wait with the GIL released (sync.py): the read-back then finds the frame done
        raw = out.read(components=4, dtype="f4", alignment=1)
        image = np.frombuffer(raw, dtype=np.float32).reshape(out_h, out_w, 4)[::-1].copy()
        return image, (time.perf_counter() - t0) * 1e3


def renderer_hooks(settings: Settings) -> dict:
    """GLThread(setup=..., teardown=...) arguments making the renderer the GL thread's per-context state:
    created with the context (compiling every shader variant, so a shader bug fails at start), released
    before it, and rebuilt with it after a GL fault. The live renderer is always `gl.state`."""
    return {"setup": lambda ctx: Renderer(ctx, settings), "teardown": lambda renderer: renderer.release()}


def delete_hook(gl):
    """store.on_delete callback: mark the volume's texture for release and ask the GL thread to drop it
    now. If the render queue is full, the release still happens: the next frame drains the marks first."""
    from server.errors import RendererBusy, RendererUnavailable

    def on_delete(volume_id: str) -> None:
        renderer = gl.state
        if renderer is None:
            return
        renderer.schedule_release(volume_id)
        try:
            gl.submit(lambda ctx: gl.state.release_pending() if gl.state is not None else None)
        except (RendererBusy, RendererUnavailable):
            pass

    return on_delete
