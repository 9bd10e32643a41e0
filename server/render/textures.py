"""Volume textures on the GPU in their native precision, uploaded once, evicted LRU under a byte budget.

Formats (what a texel of each stored dtype becomes, and how the shader gets the data value back,
value = texel * scale + offset):
    uint8   -> R8 (unsigned normalised)                       255,   0
    uint16  -> R16 (unsigned normalised)                      65535, 0
    int8    -> R8 of v + 128 (the sign bit flipped)           255,   -128
    int16   -> R16 of v + 32768 (the sign bit flipped)        65535, -32768
    float32 -> R32F                                           1,     0
Signed data is stored offset-binary in an UNSIGNED normalised format rather than as R8/R16_SNORM: SNORM
maps both -32768 and -32767 to -1.0 (GL's rule max(c / 32767, -1)), so the most negative value, the
padding value of much CT data, would not survive; offset binary is exact for every value, filters exactly
like R16 (docs/accuracy.md, "8-bit textures"), and costs no float copy (a bit flip on an integer array of
the same size, done per slab). Known limit, kept to honour native precision: llvmpipe filters R8 with ~8-bit
weights (up to 1.9 data units off across a 0 -> 255 cell, bench/texture_filter.py), as discrete GPUs do for
every format; the gradient (8 exact texelFetch) and nearest sampling are not affected. An accuracy-first
path would reconstruct linearly from texelFetch too, at ~2x the cost.
The texture filter is always GL_LINEAR (the shader fetches nearest samples with texelFetch), and wraps
clamp to the edge.

Each volume's brick grids for empty-space skipping (server/render/bricks.py) are made on first use, counted
in the same byte budget (other volumes are evicted if they push the total over) and released with the
volume.

Shaded composite frames (and unshaded trapezoidal ones of 8-bit data) also get a CORNER texture, made on
the first such frame: texel (i, j, k) holds the four stored texels (i, j, k), (i + 1, j, k), (i, j + 1, k),
(i + 1, j + 1, k) (clamped at the last sample) as RGBA of the volume's own format, so the exact trilinear
gradient (common/volume.glsl) needs 2 texelFetch instead of 8 from the same numbers, and the exact linear
value comes from the same 2: 24-37 % less time a shaded frame for 8-bit data and 10-22 % for 16-bit
(docs/performance.md; binding.corners_variant says which variants). It costs 4x the volume's bytes and
is made only when it fits the budget beside what is already resident (it never evicts another volume;
without it the 8-fetch gradient and the filtered value run).

A label volume drawn as a segmentation gets a SEGMENT-INDEX texture per list of labels a scene names:
texel (i, j, k) holds 1 + the index of its label in that list, 0 where the label is not listed (R8, or
R16 beyond 254 segments), read with texelFetch (nearest sample). Colours and opacities are uniforms of
the frame, so toggling a segment or changing its colour re-uploads nothing. The few most recent lists
are kept, counted in the budget and released with the label volume. Its per-block label sets (host
memory, server/render/label_bricks.py: what lets composite skip bricks with segments) are made once per
label volume frame, on the first composite frame that draws it, kept for the few most recent label volumes
and released with it.

Textures are keyed by (volume id, frame): each frame of a 4-D volume is its own texture (with its own brick
grids), evicted like any other; releasing a volume id releases every frame of it.

Runs on the GL thread only.
"""

from __future__ import annotations

import logging
import threading
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass

import moderngl
import numpy as np

from server.errors import VolumeTooLarge
from server.render.bricks import BrickSet
from server.render.label_bricks import LabelSets, label_sets
from server.volumes.model import Volume

log = logging.getLogger("voxcast.gl")

SEGMENT_INDEX_KEPT = 4  # segment-index textures kept (lists of labels recently drawn)
LABEL_SETS_KEPT = 4  # label volume frames whose per-block label sets are kept (host memory)
UPLOAD_SLAB_BYTES = 64 << 20  # host memory touched per upload step (a bit-flipped copy for signed data)

# dtype -> (moderngl dtype, bits to flip, scale, offset)
FORMATS: dict[str, tuple[str, int, float, float]] = {
    "uint8": ("f1", 0, 255.0, 0.0),
    "int8": ("f1", 0x80, 255.0, -128.0),
    "uint16": ("nu2", 0, 65535.0, 0.0),
    "int16": ("nu2", 0x8000, 65535.0, -32768.0),
    "float32": ("f4", 0, 1.0, 0.0),
}


@dataclass
class VolumeTexture:
    texture: moderngl.Texture3D
    nbytes: int
    value_affine: tuple[float, float]
    bricks: BrickSet | None = None  # made on the first frame that skips
    corners: moderngl.Texture3D | None = None  # RGBA corner texels (binding.corners_variant), on first use

    @property
    def total_bytes(self) -> int:
        corners = 4 * self.nbytes if self.corners is not None else 0
        return self.nbytes + (self.bricks.nbytes if self.bricks is not None else 0) + corners

    def release(self) -> None:
        self.texture.release()
        if self.corners is not None:
            self.corners.release()
            self.corners = None
        if self.bricks is not None:
            self.bricks.release()
            self.bricks = None


class TextureCache:
    """Textures by volume id. `release` and `schedule_release` are the delete hook's two halves."""

    def __init__(self, ctx: moderngl.Context, budget_bytes: int):
        self.ctx = ctx
        self.budget = int(budget_bytes)
        self.max_dim = int(ctx.info["GL_MAX_3D_TEXTURE_SIZE"])
        # (volume id, frame) -> texture, least recently used first
        self._textures: OrderedDict[tuple[str, int], VolumeTexture] = OrderedDict()
        self._pending: set[str] = set()
        self._released: set[str] = set()  # drained ids not yet taken (take_released)
        self._lock = threading.Lock()  # only _pending is touched from other threads
        # (label volume id, frame, listed labels) -> (segment-index texture, bytes), least recent first
        self._segments: OrderedDict[tuple, tuple[moderngl.Texture3D, int]] = OrderedDict()
        # (label volume id, frame) -> its per-block label sets, least recent first
        self._label_sets: OrderedDict[tuple[str, int], LabelSets] = OrderedDict()
        # what is resident, as a snapshot other threads may read (replaced whole, never mutated)
        self.resident: frozenset[tuple[str, int]] = frozenset()
        # GPU objects built from the volumes elsewhere (the light volumes), in the same budget: their bytes,
        # and a hook dropping the least recently used one (whether there was one). The renderer sets them.
        self.derived_bytes: Callable[[], int] = lambda: 0
        self.shed_derived: Callable[[], bool] = lambda: False

    @property
    def bytes_used(self) -> int:
        segments = sum(n for _, n in self._segments.values())
        return sum(t.total_bytes for t in self._textures.values()) + segments

    def segment_index(self, volume: Volume, labels: tuple[float, ...]) -> tuple[moderngl.Texture3D, float]:
        """The label volume's segment-index texture for this list of labels (module docstring), and the
        scale that turns its normalised texel back into the index (255 or 65535)."""
        self.drain_releases()
        key = (volume.id, volume.frame, labels)
        wide = len(labels) >= 255
        scale = 65535.0 if wide else 255.0
        hit = self._segments.get(key)
        if hit is not None:
            self._segments.move_to_end(key)
            return hit[0], scale
        self._check_fits(volume)
        order = np.argsort(labels, kind="stable")
        sorted_labels = np.asarray(labels, dtype=np.float64)[order]
        out = np.dtype(np.uint16 if wide else np.uint8)
        nz, ny, nx = volume.data.shape
        tex = self.ctx.texture3d((nx, ny, nz), 1, dtype="nu2" if wide else "f1", alignment=1)
        slab = max(1, UPLOAD_SLAB_BYTES // max(1, 8 * nx * ny))
        for z0 in range(0, nz, slab):
            part = np.asarray(volume.data[z0 : z0 + slab], dtype=np.float64)
            at = np.clip(np.searchsorted(sorted_labels, part), 0, len(labels) - 1)
            index = np.where(sorted_labels[at] == part, order[at] + 1, 0).astype(out)
            tex.write(np.ascontiguousarray(index), viewport=(0, 0, z0, nx, ny, part.shape[0]), alignment=1)
        tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
        self._segments[key] = (tex, nx * ny * nz * out.itemsize)
        while len(self._segments) > SEGMENT_INDEX_KEPT:
            self._segments.popitem(last=False)[1][0].release()
        return tex, scale

    def label_sets(self, volume: Volume) -> LabelSets:
        """The label volume's per-block label sets (label_bricks.label_sets), computed once per frame."""
        key = (volume.id, volume.frame)
        sets = self._label_sets.get(key)
        if sets is None:
            sets = self._label_sets[key] = label_sets(volume.data)
            while len(self._label_sets) > LABEL_SETS_KEPT:
                self._label_sets.popitem(last=False)
        self._label_sets.move_to_end(key)
        return sets

    def __contains__(self, volume_id: str) -> bool:
        """Whether any frame of the volume is resident."""
        return any(vid == volume_id for vid, _ in self.resident)

    def resident_frames(self, volume_id: str) -> list[int]:
        """Thread-safe: the frames of the volume whose textures are on the GPU now."""
        return sorted(f for vid, f in self.resident if vid == volume_id)

    def _publish(self) -> None:
        self.resident = frozenset(self._textures)

    def get(self, volume: Volume) -> VolumeTexture:
        self.drain_releases()
        key = (volume.id, volume.frame)
        tex = self._textures.get(key)
        if tex is not None:
            self._textures.move_to_end(key)
            return tex
        self._check_fits(volume)
        while self.bytes_used + self.derived_bytes() + volume.nbytes > self.budget:
            if self._textures:
                self._evict_oldest("")
            elif not self.shed_derived():
                break
        tex = self._upload(volume)
        self._textures[key] = tex
        self._publish()
        return tex

    def _evict_oldest(self, why: str) -> None:
        key = next(iter(self._textures))
        log.info("GPU budget: evicting volume %s frame %d%s", key[0], key[1], why)
        self._textures.pop(key).release()
        self._publish()

    def make_room(self, nbytes: int, why: str) -> bool:
        """Evict the least recently used volumes, never the most recent one (the volume being drawn), until
        `nbytes` held elsewhere (the light volumes) fit the budget beside what is resident;
        whether they do."""
        while len(self._textures) > 1 and self.bytes_used + nbytes > self.budget:
            self._evict_oldest(why)
        return self.bytes_used + nbytes <= self.budget

    def bricks(self, volume: Volume) -> BrickSet:
        """The volume's brick grids (computed and uploaded once, on first use)."""
        tex = self.get(volume)
        if tex.bricks is None:
            tex.bricks = BrickSet(self.ctx, volume.data, volume.value_range)
            # the grids (1/64 of an R8 volume's size, at most) may push the total over: evict others
            while len(self._textures) > 1 and self.bytes_used > self.budget:
                self._evict_oldest(" (for brick grids)")
        return tex.bricks

    def corners(self, volume: Volume) -> moderngl.Texture3D | None:
        """The volume's corner texture (module docstring), made on first use when 4x the volume's bytes
        fit the budget beside everything resident; None when they do not (the 8-fetch gradient runs)."""
        tex = self.get(volume)
        if tex.corners is None:
            if self.bytes_used + 4 * volume.nbytes > self.budget:
                return None
            tex.corners = self._texture(volume, 4, corner_texels, moderngl.NEAREST)  # texelFetch only
        return tex.corners

    def _check_fits(self, volume: Volume) -> None:
        if max(volume.dims) > self.max_dim:
            raise VolumeTooLarge(
                f"volume {volume.id} has dims {list(volume.dims)}; this GPU renders at most {self.max_dim} "
                "samples per axis (GL_MAX_3D_TEXTURE_SIZE)"
            )
        if volume.nbytes > self.budget:
            raise VolumeTooLarge(
                f"volume {volume.id} needs {volume.nbytes} bytes of GPU memory, over the budget of "
                f"{self.budget} bytes (VOXCAST_GPU_BUDGET_BYTES)"
            )

    def _upload(self, volume: Volume) -> VolumeTexture:
        _, _, scale, offset = FORMATS[volume.data.dtype.name]
        tex = self._texture(volume, 1, lambda part: part, moderngl.LINEAR)
        return VolumeTexture(tex, volume.nbytes, (scale, offset))

    def _texture(self, volume: Volume, components: int, texels, filter_: int) -> moderngl.Texture3D:
        """A 3D texture of the volume's stored format (FORMATS) with `components` channels, written in
        z-slabs of at most UPLOAD_SLAB_BYTES: texels(slab of stored texels) gives each slab's channels."""
        data = volume.data
        mgl_dtype, flip, _, _ = FORMATS[data.dtype.name]
        nz, ny, nx = data.shape
        tex = self.ctx.texture3d((nx, ny, nz), components, dtype=mgl_dtype, alignment=1)
        try:
            slab = max(1, UPLOAD_SLAB_BYTES // max(1, components * nx * ny * data.dtype.itemsize))
            for z0 in range(0, nz, slab):
                part = np.ascontiguousarray(data[z0 : z0 + slab])
                if flip:  # offset binary: reinterpret as unsigned and flip the sign bit (v + 2^(bits-1))
                    part = part.view(np.dtype(f"u{data.dtype.itemsize}")) ^ flip
                tex.write(texels(part), viewport=(0, 0, z0, nx, ny, part.shape[0]), alignment=1)
        except BaseException:
            tex.release()
            raise
        tex.filter = (filter_, filter_)
        tex.repeat_x = tex.repeat_y = tex.repeat_z = False
        return tex

    def release(self, volume_id: str) -> None:
        """Release every frame's texture of the volume."""
        for key in [k for k in self._textures if k[0] == volume_id]:
            self._textures.pop(key).release()
        for key in [k for k in self._segments if k[0] == volume_id]:
            self._segments.pop(key)[0].release()
        for key in [k for k in self._label_sets if k[0] == volume_id]:
            del self._label_sets[key]
        self._publish()

    def schedule_release(self, volume_id: str) -> None:
        """Thread-safe: mark a volume's texture for release at the GL thread's next chance."""
        with self._lock:
            self._pending.add(volume_id)

    def drain_releases(self) -> None:
        with self._lock:
            pending, self._pending = self._pending, set()
        for vid in pending:
            self.release(vid)
        self._released |= pending

    def take_released(self) -> set[str]:
        """The ids of the volumes released for deletion since the last call (the renderer's other caches
        built from them go too: server/render/light_volume.py)."""
        done, self._released = self._released, set()
        return done

    def release_all(self) -> None:
        while self._textures:
            self._textures.popitem()[1].release()
        while self._segments:
            self._segments.popitem()[1][0].release()
        self._label_sets.clear()
        self._publish()


def corner_texels(slab: np.ndarray) -> np.ndarray:
    """(nz, ny, nx) texels -> (nz, ny, nx, 4): per texel itself, its +x, +y and +x+y neighbours in the same
    slice (the last column / row repeated at the far faces, where the gradient's cell is clamped anyway)."""
    x1 = np.concatenate([slab[:, :, 1:], slab[:, :, -1:]], axis=2)
    out = np.empty(slab.shape + (4,), dtype=slab.dtype)
    out[..., 0] = slab
    out[..., 1] = x1
    out[..., 2] = np.concatenate([slab[:, 1:, :], slab[:, -1:, :]], axis=1)
    out[..., 3] = np.concatenate([x1[:, 1:, :], x1[:, -1:, :]], axis=1)
    return out
