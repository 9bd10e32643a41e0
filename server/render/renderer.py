"""The renderer: owns every GL object (programs, volume textures, TF textures, the float framebuffer).

Created ON the GL thread as its per-context state (server/render/service.py makes it with each context)
and only ever used there. A frame
renders into an RGBA32F framebuffer and is read back as float32 (H, W, 4) with row 0 at the TOP (GL's
rows run bottom-up, so the read-back is flipped); quantising and encoding happen elsewhere, off this
thread. The read-back goes into a buffer kept per frame size and is flipped from there into the frame's
own array, the one the npy body is sent from (server/api/encode.py): reading into a new bytes object
each frame and flipping that touched 8 MB of fresh memory, ~1500 page faults and 5-12 ms a 512x512
frame on this VM, where the kept buffer and the flip cost 1.6 ms (0.1 ms at 192x192). What to draw was
decided in plan.py, how in binding.py; this module owns the objects and draws.

The host's march (Settings.march, read here once): "fragment" draws one triangle over the viewport
(raycast.frag, one fragment per pixel), cleared to the background first and scissored to the binding's
rectangle (the pixels whose rays can meet the volume; llvmpipe shades no other); "compute" clears the
same way and dispatches the 8 x 8 work groups of raycast.comp over that rectangle only, which store into
the framebuffer's colour texture (or the upscaler's low-resolution one) as an image; everything after
that (the upscale pass, the read-back) is the same for both.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass

import moderngl
import numpy as np

from server.config import Settings
from server.render.binding import FRAME_IMAGE_UNIT, MARCHES, bind, refine_binding
from server.render.centre import TileCentring
from server.render.light_volume import LightVolumes
from server.render.lru import ReleasingLRU
from server.render.offscreen import FloatTarget
from server.render.plan import RenderPlan
from server.render.programs import ProgramCache, set_uniforms
from server.render.sync import gil_free_finish
from server.render.textures import TextureCache
from server.render.upscale import UPSCALE_UNIT, Upscaler
from server.volumes.model import Volume

log = logging.getLogger("voxcast.gl")

TF_TEXTURES_KEPT = 16


@dataclass(frozen=True)
class Frame:
    image: np.ndarray  # float32 (H, W, 4) linear RGB + alpha, row 0 at the top
    ms: float  # draw + read-back on the GL thread
    variant: str  # the program that ran (binding.variant_name: ".../compute" on the compute path)
    rays: tuple[int, int]  # (width, height) of the rays cast: fewer than the image's at resolution_scale < 1


class Renderer:
    def __init__(self, ctx: moderngl.Context, settings: Settings, compile_all: bool = True):
        self.ctx = ctx
        self.settings = settings
        self.march = settings.march  # MARCHES: the stage every frame of this host runs (binding.bind)
        assert self.march in MARCHES, self.march
        self.programs = ProgramCache(ctx, self.march)  # a context without GL 4.3 refuses "compute" here
        self.textures = TextureCache(ctx, settings.gpu_budget_bytes)
        # shadow_method "volume" (light_volume.py), in the textures' GPU budget
        self.light_volumes = LightVolumes(ctx, self.programs, self.textures.make_room)
        self.textures.derived_bytes = lambda: self.light_volumes.nbytes
        self.textures.shed_derived = self.light_volumes.shed_oldest
        self._tf: ReleasingLRU = ReleasingLRU(TF_TEXTURES_KEPT)  # key -> moderngl.Texture
        # the output: a renderbuffer for the fragment path, a texture the compute path can store into
        # (RGBA32F: raycast.comp's image format)
        self._output = FloatTarget(ctx, texture=self.march == "compute")
        self._finish = gil_free_finish()
        self._readback: np.ndarray | None = None  # float32 (H, W, 4), GL's row order: the last frame's size
        self.upscaler = Upscaler(ctx)  # interactive quality (built at start: a shader bug fails the boot)
        self.centring = TileCentring(ctx)  # llvmpipe: the frame's centre on a tile corner (centre.py)
        self.compile_seconds = self.programs.compile_all() if compile_all else 0.0
        # every other variant, built between renders right after boot (compile_next)
        self._unbuilt = self.programs.pending() if compile_all else []
        self._unbuilt_since = time.perf_counter()

    @property
    def gpu_bytes(self) -> int:
        """GPU memory held: volume textures (with their brick grids and corner textures), TF tables and the
        frame buffer."""
        tf = sum(t.width * t.height * 16 for t in self._tf.values())
        return (self.textures.bytes_used + tf + self._output.nbytes + self.upscaler.nbytes
                + self.centring.nbytes + self.light_volumes.nbytes)

    # -- lifetimes ----------------------------------------------------------------------------------
    def schedule_release(self, volume_id: str) -> None:
        """Thread-safe (the store's delete hook): the texture goes at the GL thread's next chance."""
        self.textures.schedule_release(volume_id)

    def release_pending(self, _ctx=None) -> None:
        self.textures.drain_releases()
        self.light_volumes.release_volumes(self.textures.take_released())

    def release(self) -> None:
        self.textures.release_all()
        self._tf.clear()  # releases each texture
        self.light_volumes.release()
        self._output.release()
        self.upscaler.release()
        self.centring.release()
        self.programs.release()

    def compile_next(self, _ctx=None) -> bool:
        """GL thread, when no render waits (GLThread.idle): build one of the variants the boot left, so a
        v2 scene's first frame rarely waits for its program. Whether any is left."""
        more = self.programs.compile_next(self._unbuilt)
        if not more:
            log.info("all %d raycast programs built, %.1f s after boot", len(self.programs),
                     time.perf_counter() - self._unbuilt_since)
        return more

    @property
    def programs_pending(self) -> int:
        return len(self._unbuilt)

    # -- pieces -------------------------------------------------------------------------------------
    def _table_texture(self, key: str, table: np.ndarray) -> moderngl.Texture:
        """A TF table as a float texture, cached by key (least recently used out first): the 1D lookup
        table (N, 4) as N x 1, the TF's pieces (3, P, 4) as P x 3 (server/core/preintegration.py)."""
        tex = self._tf.get(key)
        if tex is None:
            rgba = np.ascontiguousarray(table, dtype=np.float32)
            size = (rgba.shape[1], rgba.shape[0]) if rgba.ndim == 3 else (rgba.shape[0], 1)
            tex = self.ctx.texture(size, 4, data=rgba, dtype="f4")
            tex.filter = (moderngl.LINEAR, moderngl.LINEAR)
            tex.repeat_x = tex.repeat_y = False
            self._tf[key] = tex  # the least recently used one is released when over TF_TEXTURES_KEPT
        return tex

    # -- a frame ------------------------------------------------------------------------------------
    def draw(self, volume: Volume, plan: RenderPlan) -> Frame:
        """Draw one frame: the binding (server/render/binding.py) picks the program and its inputs."""
        t0 = time.perf_counter()
        if plan.refine_threshold is not None and plan.output_size is not None and self.march != "fragment":
            # the refine pass is a fragment program: the compute path casts every pixel's ray instead
            # (the error target holds, at the full frame's cost)
            plan = dataclasses.replace(plan, width=plan.output_size[0], height=plan.output_size[1],
                                       output_size=None, refine_threshold=None)
        # llvmpipe: the fragment path's frame centred on a corner of its tiles (server/render/centre.py)
        origin = self.centring.origin(plan.width, plan.height) if self.march == "fragment" else (0, 0)
        self.light_volumes.release_volumes(self.textures.take_released())  # deleted volumes' light volumes
        bound = bind(plan, volume, self.textures, self._table_texture, self.march, origin,
                     self.light_volumes.get)
        program = self.programs.get(bound.defines)
        prog = program.program
        out_w, out_h = plan.output_size or (plan.width, plan.height)
        upscaled = (out_w, out_h) != (plan.width, plan.height)
        out = self._output.framebuffer(out_w, out_h)
        fbo = self.upscaler.low_res_target(plan.width, plan.height) if upscaled else out

        read_from, read_at = out, (0, 0)
        for unit, texture in bound.textures.items():
            texture.use(location=unit)
        set_uniforms(prog, bound.uniforms)
        self.ctx.disable(moderngl.BLEND | moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        x0, y0, x1, y1 = bound.rect or (0, 0, plan.width, plan.height)  # window pixels of the frame
        marched = x1 > x0 and y1 > y0
        if bound.march == "compute":
            image = fbo.color_attachments[0]  # the low-resolution texture, or the output's
            # what a pixel outside bound.rect shows: it is not dispatched (inside it, a missing ray stores it)
            fbo.clear(*plan.background, 0.0)
            if marched:
                image.bind_to_image(FRAME_IMAGE_UNIT, read=False, write=True)
                gx, gy = program.groups  # work groups over the rectangle only
                prog.run(-(-(x1 - x0) // gx), -(-(y1 - y0) // gy))
                # image stores are incoherent: make them visible to the upscaler's fetches and the read-back
                self.ctx.memory_barrier()
        else:
            target = fbo
            if origin != (0, 0):  # drawn at an offset in a larger target (server/render/centre.py)
                target = self.centring.target(plan.width + origin[0], plan.height + origin[1])
            target.use()
            target.viewport = (*origin, plan.width, plan.height)
            # what a pixel whose ray misses shows: those outside bound.rect are not drawn, the others are
            # discarded (raycast.frag's MISS_EXIT)
            target.clear(*plan.background, 0.0, viewport=(*origin, plan.width, plan.height))
            if marched:
                target.scissor = (origin[0] + x0, origin[1] + y0, x1 - x0, y1 - y0)
                program.vao.render(moderngl.TRIANGLES, vertices=3)
                target.scissor = None
            if origin != (0, 0):
                if upscaled:  # the low-resolution frame where the upscaler and the refine pass read it
                    self.centring.copy(fbo, plan.width, plan.height, origin)
                else:  # the still frame is read back from its rectangle of the target
                    read_from, read_at = target, origin
        name = bound.name
        if upscaled and plan.refine_threshold is not None:
            name = self._refine(plan, bound, out, out_w, out_h)  # error_target: march where it is not smooth
        elif upscaled:  # resolution scale < 1: resample on the GPU, read back only the full-size frame
            self.upscaler.draw(out, out_w, out_h)
        self._finish()  # wait with the GIL released (sync.py): the read-back then finds the frame done
        if self._readback is None or self._readback.shape != (out_h, out_w, 4):
            self._readback = np.empty((out_h, out_w, 4), np.float32)
        read_from.read_into(self._readback, viewport=(*read_at, out_w, out_h), components=4, dtype="f4",
                            alignment=1)
        image = self._readback[::-1].copy()  # row 0 at the top; the frame's own memory, as the body sends it
        return Frame(image, (time.perf_counter() - t0) * 1e3, name, (plan.width, plan.height))

    def _refine(self, plan: RenderPlan, bound, out: moderngl.Framebuffer, out_w: int, out_h: int) -> str:
        """The output-size pass of a refined frame (binding.refine_binding): interpolate the coarse frame
        where it is smooth, march elsewhere. Returns the variant name."""
        refined = refine_binding(bound, plan, UPSCALE_UNIT)
        program = self.programs.get(refined.defines)
        prog = program.program
        self.upscaler.low_res_texture().use(location=UPSCALE_UNIT)
        set_uniforms(prog, refined.uniforms)
        out.use()
        out.viewport = (0, 0, out_w, out_h)
        out.clear(*plan.background, 0.0)  # where a marched pixel's ray misses (raycast.frag's MISS_EXIT)
        program.vao.render(moderngl.TRIANGLES, vertices=3)
        return refined.name

    def render(self, volume: Volume, plan: RenderPlan) -> tuple[np.ndarray, float]:
        """Draw one frame; returns (float32 (H, W, 4) linear RGB + alpha, row 0 at the top; milliseconds)."""
        frame = self.draw(volume, plan)
        return frame.image, frame.ms
