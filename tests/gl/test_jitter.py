"""Per-pixel jitter of composite's sample grid (shaders/common/march.glsl, ray_jitter): deterministic,
exact for homogeneous material (the shorter first segment is integrated with its true length), and it turns
the sample grid's wood-grain rings into noise (measured as the low-passed error against the reference)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from server.core.reference import render_reference
from tests.gl.helpers import render, scene, volume

BG = [0.1, 0.2, 0.3]
C = [0.9, 0.5, 0.2]
CAM = {"position": [40, 30, 26], "target": [9.5, 9.5, 9.5], "up": [0, 0, 1], "fov_deg": 30}


def shell(n=20) -> np.ndarray:
    """A smooth ball, v = 1000 exp(-3 r^2): its steep TF band crosses it as a thin shell."""
    x = np.linspace(-1, 1, n)
    zz, yy, xx = np.meshgrid(x, x, x, indexing="ij")
    return (1000 * np.exp(-3 * (xx**2 + yy**2 + zz**2))).astype(np.float32)


SHELL_TF = {"color": [[0, 1, 0.6, 0.3], [1000, 1, 1, 1]],
            "opacity": [[0, 0], [380, 0], [420, 0.9], [460, 0]], "unit_distance": 1.0}


def low_passed(err: np.ndarray, k: int = 3) -> np.ndarray:
    """Mean of the error over k x k pixel blocks: noise averages out, rings (structured error) stay."""
    h, w = (err.shape[0] // k) * k, (err.shape[1] // k) * k
    return err[:h, :w].reshape(h // k, k, w // k, k, -1).mean(axis=(1, 3))


def test_same_request_same_bytes(gl, renderer):
    vol = volume(shell())
    sc = scene(width=24, height=20, camera=CAM, transfer_function=SHELL_TF, sample_distance=0.7,
               background=BG)
    a = render(gl, renderer, vol, sc)
    b = render(gl, renderer, vol, sc)
    assert np.array_equal(a, b)
    off = render(gl, renderer, vol, replace(sc, jitter=False))
    assert np.abs(a - off).max() > 1e-3  # it does move the samples


@pytest.mark.parametrize("pre", [True, False])
def test_homogeneous_material_is_exact_with_jitter(gl, renderer, pre):
    """Constant volume: every ray's first (jittered) and last segments have their true lengths, so every
    pixel is the closed form 1 - (1 - alpha)^(L / unit) of its chord, whatever its jitter."""
    vol = volume(np.full((6, 6, 6), 50.0, np.float32))
    sc = scene(width=5, height=5, transfer_function={"color": [[0, *C]], "opacity": [[0, 0.3]]},
               background=BG, sample_distance=0.37, preintegration=pre, jitter=True,
               camera={"position": [-4, 2.5, 2.5], "target": [0, 2.5, 2.5], "up": [0, 0, 1],
                       "projection": "orthographic", "ortho_height": 4.0})
    img = render(gl, renderer, vol, sc)
    a = 1 - 0.7**5.0
    want = np.array([*(np.array(C) * a + (1 - a) * np.array(BG)), a])
    np.testing.assert_allclose(img, np.broadcast_to(want, img.shape), atol=3e-6)


def test_jitter_turns_rings_into_noise(gl, renderer):
    """A thin shell (TF band 80 units wide on a steep ball) at a coarse step (0.7 voxel, ~2 samples
    across the band), point-sampled TF: without jitter the error against the converged reference is
    rings a few pixels wide; with jitter it is pixel-scale noise of the same RMS, so its 3x3-block mean
    drops (measured 2.8e-2 -> 1.4e-2, asserted 1.4x). Pre-integration alone removes the rings and 92 % of
    the error (RMSE 4.6e-2 -> 3.6e-3, with or without jitter; docs/accuracy.md)."""
    vol = volume(shell())
    base = dict(width=160, height=120, camera=CAM, transfer_function=SHELL_TF, sample_distance=0.7,
                background=BG, preintegration=False)
    ref = render_reference(vol.data, vol.geometry, scene(**base), step=0.1)
    rms = {}
    for jit in (False, True):
        img = render(gl, renderer, vol, scene(**base, jitter=jit))
        rms[jit] = float(np.sqrt(np.mean(low_passed(img - ref) ** 2)))
    assert ref[..., 3].max() > 0.3
    assert rms[True] * 1.4 < rms[False], rms
