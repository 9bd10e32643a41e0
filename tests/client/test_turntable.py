"""Turntable movies rendered by the client against the real service: GIF and MP4, sync and async."""

from __future__ import annotations

import asyncio

import imageio.v3 as iio
import numpy as np
import pytest
from PIL import Image

from tests.client.conftest import TOKEN, ball
from voxcast.client import AsyncClient, orbit_path


@pytest.fixture
def volume(client):
    vol = client.upload(ball(24), name="turntable", spacing=[1, 1, 1.5])
    yield vol
    client.delete(vol)


def test_gif_turntable_frames_are_the_renders_of_one_turn(client, volume, tmp_path):
    scene = client.scene(volume, "mr-default", width=40, height=40, elevation=15)
    path = client.turntable(volume, scene, frames=8, path=tmp_path / "spin.gif", fps=8, progress=False)
    gif = Image.open(path)
    assert gif.n_frames == 8 and gif.size == (40, 40) and gif.info["loop"] == 0
    # frame n is the still render of the n-th camera of the turn (the GIF palette aside)
    cams = orbit_path(scene.camera, 8)
    for n in (0, 3):
        gif.seek(n)
        want = np.asarray(client.render(volume, scene.with_(camera=cams[n])).convert("RGB"), dtype=int)
        got = np.asarray(gif.convert("RGB"), dtype=int)
        assert np.abs(got - want).mean() < 4
    np.testing.assert_allclose(
        np.linalg.norm(np.subtract(cams[3].position, cams[3].target)),
        np.linalg.norm(np.subtract(scene.camera.position, scene.camera.target)),
    )
    gif.seek(0)
    first = np.asarray(gif.convert("RGB"), dtype=int)
    gif.seek(2)  # a quarter turn later: the flattened ball shows its other side
    assert np.abs(np.asarray(gif.convert("RGB"), dtype=int) - first).mean() > 2


def test_async_mp4_turntable_with_odd_sides(service, volume, tmp_path):
    async def main():
        async with AsyncClient(service.url, token=TOKEN) as c:
            scene = await c.scene(volume, "mr-default", width=33, height=25)
            path = await c.turntable(volume, scene, frames=6, path=tmp_path / "spin.mp4", progress=False)
            return path, await c.render(volume, scene)

    path, still = asyncio.run(main())
    frames = np.stack(list(iio.imiter(path)))
    assert frames.shape == (6, 26, 34, 3)  # padded to even sides for H.264's yuv420p
    # H.264 is lossy: the first frame is the first camera's still, up to the codec's error
    diff = np.abs(frames[0, :25, :33].astype(int) - np.asarray(still.convert("RGB"), dtype=int))
    assert (
        np.asarray(still).max() > 100
        and diff.mean() < 6
        and np.abs(frames[1].astype(int) - frames[0]).mean() > 1
    )


def test_turntable_refuses_other_extensions(client, volume, tmp_path):
    with pytest.raises(ValueError, match=".mp4 or .gif"):
        client.turntable(volume, client.scene(volume), path=tmp_path / "spin.avi")
