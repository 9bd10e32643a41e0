"""Turntable movies: the scenes of one turn around the target, and a writer for MP4 or GIF.

MP4 goes through imageio's ffmpeg plugin, whose binary comes in the imageio-ffmpeg wheel (H.264, yuv420p,
which needs even sides: odd frames are padded by one row or column of their edge); GIF through Pillow,
looping forever. Frames arrive as PNG renders (8-bit, lossless) in the order of the turn.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from voxcast.client.scene import Scene
from voxcast.client.volume import orbit_path

FORMATS = (".mp4", ".gif")


def turntable_scenes(scene: Scene, frames: int, degrees: float = 360.0) -> list[Scene]:
    """`frames` PNG scenes turning `scene`'s camera about its target around the camera's up axis."""
    still = scene.with_(format="png")
    return [still.with_(camera=cam) for cam in orbit_path(scene.camera, frames, degrees)]


def check_path(path: str | Path) -> Path:
    path = Path(path)
    if path.suffix.lower() not in FORMATS:
        raise ValueError(f"turntable path must end in {' or '.join(FORMATS)}, got {path.name!r}")
    return path


class MovieWriter:
    """Write RGB frames (H, W, 3) uint8 one by one; `close()` finishes the file."""

    def __init__(self, path: str | Path, fps: float):
        try:
            import imageio.v2 as imageio
        except ImportError as e:  # pragma: no cover - depends on the extras installed
            raise ImportError("turntable() needs imageio: pip install 'voxcast-client[movie]'") from e
        self.path = check_path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.fps = fps
        self._gif: list[np.ndarray] | None = None
        if self.path.suffix.lower() == ".gif":
            self._gif = []
        else:
            self._mp4 = imageio.get_writer(
                self.path,
                format="FFMPEG",
                fps=fps,
                codec="libx264",
                pixelformat="yuv420p",
                macro_block_size=1,
                quality=8,
            )

    def append(self, frame: np.ndarray) -> None:
        frame = np.asarray(frame)[..., :3]
        if self._gif is not None:
            self._gif.append(frame)
            return
        pad = ((0, frame.shape[0] % 2), (0, frame.shape[1] % 2), (0, 0))
        self._mp4.append_data(np.pad(frame, pad, mode="edge") if any(p[1] for p in pad[:2]) else frame)

    def close(self) -> None:
        if self._gif is not None:
            from PIL import Image

            first, *rest = (Image.fromarray(f) for f in self._gif)
            first.save(
                self.path, save_all=True, append_images=rest, loop=0, duration=max(20, round(1000 / self.fps))
            )
        else:
            self._mp4.close()


def progress(total: int, enabled: bool, desc: str):
    """A tqdm bar (notebook-aware), or a silent stand-in when disabled or tqdm is not installed."""
    if enabled:
        try:
            from tqdm.auto import tqdm

            return tqdm(total=total, desc=desc, unit="frame")
        except ImportError:
            pass
    return _Silent()


class _Silent:
    def update(self, n: int = 1) -> None:
        pass

    def close(self) -> None:
        pass
