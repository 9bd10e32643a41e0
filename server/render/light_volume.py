"""The light-transmittance volumes of shadowed composites (`shadow_method: "volume"`, issue 19): built on
the GL thread before the frame that needs one, by shaders/lightvol.comp (one invocation per texel, the
frame's own march code and defines), and kept in a least-recently-used cache keyed by
plan.LightVolumePlan.key: the volume and frame, the TF, the light direction, crop and clip planes, the
segments, gradient opacity and the shadow step; never the camera, so an orbit reuses it.

Light volumes count against the GPU budget (VOXCAST_GPU_BUDGET_BYTES) with the volume textures: a new one
first evicts other volumes' textures (an upload brings them back in well under a second), then the least
recently used light volumes (each a build of seconds); when it cannot fit beside the volume being drawn,
the frame marches shadow rays instead (`X-Render-Variant` then lacks `/light-volume`), as a host without
compute shaders does.
GL thread only; moderngl objects never leave server/render/.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

import moderngl

from server.render.binding import LIGHT_VOLUME_IMAGE_UNIT, Binding
from server.render.lru import ReleasingLRU
from server.render.plan import LightVolumePlan
from server.render.programs import ProgramCache, set_uniforms

log = logging.getLogger("voxcast.gl")

LIGHT_VOLUMES_KEPT = 4  # a few lights / TFs of the volumes being looked at (16M texels, 64 MB at most each)
GROUP = 4  # shaders/lightvol.comp's local size per axis


class LightVolumes:
    def __init__(self, ctx: moderngl.Context, programs: ProgramCache, make_room: Callable[[int, str], bool]):
        self.ctx = ctx
        self.programs = programs
        self.make_room = make_room  # TextureCache.make_room: whether n more bytes fit the GPU budget
        self._lru: ReleasingLRU = ReleasingLRU(LIGHT_VOLUMES_KEPT)  # key -> moderngl.Texture (3-D, R32F)
        self._owners: dict[str, str] = {}  # key -> the id of the volume it was built from
        self.builds = 0  # how many were built (tests: a camera move builds none)
        self.last_build_ms = 0.0

    @property
    def nbytes(self) -> int:
        return sum(texels_bytes((t.width, t.height, t.depth)) for t in self._lru.values())

    def __len__(self) -> int:
        return len(self._lru)

    def __contains__(self, key: str) -> bool:
        return key in self._lru

    def release_volumes(self, volume_ids: set[str]) -> None:
        """Drop the light volumes built from these (deleted) volumes at once, not when the
        LRU gets to them."""
        for key in [k for k in self._lru if self._owners.get(k) in volume_ids]:
            self._lru.pop(key).release()

    def get(self, lv: LightVolumePlan, build: Binding) -> moderngl.Texture | None:
        """The light volume of `lv`, built by running `build` unless cached; None without compute shaders."""
        if not self.programs.computes:
            return None
        tex = self._lru.get(lv.key)
        if tex is None:
            if not self._fits(texels_bytes(lv.size)):
                log.info("light volume %s (%d x %d x %d) does not fit the GPU budget: shadow rays instead",
                         lv.key, *lv.size)
                return None
            tex = self._build(lv, build)
            self._lru[lv.key] = tex
            self._owners = {k: self._owners.get(k, lv.volume_id) for k in self._lru}
        return tex

    def _fits(self, nbytes: int) -> bool:
        """Make room for a new light volume of `nbytes`: other volumes' textures go first, then the least
        recently used light volumes; whether it fits the budget then."""
        why = " (for a light volume)"
        while not self.make_room(self.nbytes + nbytes, why) and self.shed_oldest(why):
            pass
        return self.make_room(self.nbytes + nbytes, why)

    def shed_oldest(self, why: str = " (for a volume texture)") -> bool:
        """Drop the least recently used light volume (TextureCache.shed_derived); whether there was one."""
        if not self._lru:
            return False
        key, _ = self._lru.popitem()  # releases it (ReleasingLRU)
        log.info("GPU budget: dropping light volume %s%s", key, why)
        return True

    def _build(self, lv: LightVolumePlan, build: Binding) -> moderngl.Texture:
        t0 = time.perf_counter()
        prog = self.programs.light_volume(build.defines)
        tex = self.ctx.texture3d(lv.size, 1, dtype="f4")
        tex.filter = (moderngl.LINEAR, moderngl.LINEAR)
        tex.repeat_x = tex.repeat_y = tex.repeat_z = False
        for unit, texture in build.textures.items():
            texture.use(location=unit)
        set_uniforms(prog, build.uniforms)
        tex.bind_to_image(LIGHT_VOLUME_IMAGE_UNIT, read=False, write=True)
        prog.run(*(-(-n // GROUP) for n in lv.size))
        self.ctx.memory_barrier()  # image stores are incoherent: visible to the frame's texture fetches
        self.builds += 1
        self.ctx.finish()
        self.last_build_ms = (time.perf_counter() - t0) * 1e3
        log.info("light volume %s (%d x %d x %d) built in %.0f ms", lv.key, *lv.size, self.last_build_ms)
        return tex

    def release(self) -> None:
        self._lru.clear()


def texels_bytes(size: tuple[int, int, int]) -> int:
    """The bytes of an R32F 3-D texture of `size` texels."""
    return size[0] * size[1] * size[2] * 4
