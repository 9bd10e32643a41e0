"""The benchmark's fixed scenes: the volumes (synthetic CT-like phantom, real MRI, a linear uint16 field)
and their renders.

Everything is deterministic: the phantom is analytic, the MRI is the service's embedded demo head
(server/demo/ch2.nii.gz, the Colin27 T1 'ch2'), read byte for byte, and the linear field's exact frames
are known (server/core/reference_linear.py): the truth for transfer functions of narrow spikes, which
the sampling reference cannot resolve.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

import server
from server.api.schemas import Scene as SceneBody
from server.core.scene import Scene
from server.volumes.model import Geometry

MRI_PATH = Path(server.__file__).resolve().parent / "demo" / "ch2.nii.gz"  # package data: a plain file


def scene_of(body: dict) -> Scene:
    """A Scene body as the service reads it: validated by the API's model (the same 422 checks), then
    converted to the core scene the plan and the reference renderer take."""
    return SceneBody.model_validate(body).to_core()


@dataclass(frozen=True)
class BenchVolume:
    name: str
    data: np.ndarray  # (nz, ny, nx)
    geometry: Geometry
    linear: tuple[float, tuple[float, float, float]] | None = None  # (v0, g): sample (i, j, k) = v0 + g.ijk


@dataclass(frozen=True)
class BenchScene:
    name: str
    volume: str  # BenchVolume.name
    scene: dict  # a Scene body without width/height/sample_distance/samples_per_pixel


def ct_phantom(n: int = 96, nz: int | None = None) -> BenchVolume:
    """A CT-like head in Hounsfield units (int16): air, scalp, bone shell, brain, ventricles, calcifications;
    n x n x nz samples (nz default 0.75 n, spacing 1 x 1 x 1.5; another nz keeps the head's extent: the
    slice spacing becomes 1.5 * 0.75 n / nz).

    Edges are smooth over ~1 voxel (a logistic profile), as a scanner's point spread makes them.
    """
    default_nz = int(n * 0.75)
    nz = nz or default_nz
    z, y, x = np.meshgrid(np.linspace(-1, 1, nz), np.linspace(-1, 1, n), np.linspace(-1, 1, n), indexing="ij")
    r = np.sqrt((x / 0.85) ** 2 + (y / 0.95) ** 2 + (z / 0.9) ** 2)
    edge = 1.5 / n  # ~1 voxel in these units

    def inside(rr, radius):
        return 1.0 / (1.0 + np.exp(np.clip((rr - radius) / edge, -50, 50)))

    hu = -1000.0 + 1040.0 * inside(r, 0.92)  # soft tissue (40 HU)
    shell = inside(r, 0.86) - inside(r, 0.78)
    hu += 960.0 * shell  # bone ~1000 HU
    brain = inside(r, 0.78)
    hu += (30.0 - 40.0) * brain + 8.0 * np.sin(9 * x) * np.sin(7 * y) * brain  # grey/white texture
    vent = np.sqrt(((np.abs(x) - 0.15) / 0.1) ** 2 + (y / 0.3) ** 2 + ((z - 0.1) / 0.15) ** 2)
    hu -= 30.0 * inside(vent, 1.0)  # CSF (~0 HU)
    for cx, cy, cz in ((0.3, -0.2, 0.2), (-0.25, 0.35, -0.1), (0.05, 0.1, 0.45)):
        d = np.sqrt((x - cx) ** 2 + (y - cy) ** 2 + (z - cz) ** 2)
        hu += 700.0 * inside(d, 0.05)  # calcifications
    dz = 1.5 if nz == default_nz else 1.5 * default_nz / nz
    return BenchVolume("ct_phantom", np.round(hu).astype(np.int16), Geometry(spacing=(1.0, 1.0, dz)))


def mri_head(path: Path | None = None) -> BenchVolume:
    """Colin27 'ch2' T1 head (181 x 217 x 181, uint8, 1 mm, RAS), read with nibabel."""
    import nibabel as nib

    img = nib.load(str(path or MRI_PATH))
    vol = np.asanyarray(img.dataobj)  # (i, j, k)
    a = img.affine
    spacing = np.linalg.norm(a[:3, :3], axis=0)
    direction = a[:3, :3] / spacing
    geometry = Geometry(spacing=tuple(map(float, spacing)), origin=tuple(map(float, a[:3, 3])),
                        direction=tuple(tuple(map(float, row)) for row in direction))
    return BenchVolume("mri_ch2", np.ascontiguousarray(vol.transpose(2, 1, 0)), geometry)


def linear_u16(n: int = 64) -> BenchVolume:
    """uint16 samples 0 + g . (i, j, k) spanning 0 .. 64,770 of the 65,535 range (n x 0.75 n x 0.6 n)."""
    dims = (n, int(n * 0.75), int(n * 0.6))
    g = tuple(float(np.floor(65535 * f / (m - 1))) for f, m in zip((0.7, 0.2, 0.1), dims))
    i, j, k = np.meshgrid(*(np.arange(m, dtype=np.float64) for m in dims), indexing="ij")
    v = g[0] * i + g[1] * j + g[2] * k
    data = np.ascontiguousarray(np.transpose(v, (2, 1, 0)).astype(np.uint16))
    return BenchVolume("linear_u16", data, Geometry(spacing=(1.0, 1.0, 1.0)), (0.0, g))


def camera_for(vol: BenchVolume, azimuth_deg: float = 35.0, elevation_deg: float = 20.0,
               distance: float = 2.2, fov_deg: float = 30.0) -> dict:
    nz, ny, nx = vol.data.shape
    g = vol.geometry
    centre = g.index_to_world(np.array([nx - 1, ny - 1, nz - 1]) / 2.0)
    diag = float(np.linalg.norm((np.array([nx, ny, nz]) - 1) * np.asarray(g.spacing)))
    az, el = np.radians(azimuth_deg), np.radians(elevation_deg)
    # RAS: look at the face (+y anterior) from the front-right, slightly above
    eye = centre + distance * diag * np.array([np.sin(az) * np.cos(el), np.cos(az) * np.cos(el), np.sin(el)])
    return {"position": eye.tolist(), "target": centre.tolist(), "up": [0, 0, 1], "fov_deg": fov_deg}


SHADING = {"ambient": 0.2, "diffuse": 0.7, "specular": 0.3, "shininess": 24}


def spike_tf(widths=(1.0, 2.0, 5.0), centres=(20000.37, 33000.71, 46000.13), unit_distance=0.002) -> dict:
    """Narrow opacity spikes (peak 0.9, `widths` data units wide, 0.0015 %-0.008 % of the range) under a
    colour ramp: what a 256-node pre-integration table could not hold (issue 17)."""
    opacity = []
    for c, w in zip(centres, widths):
        opacity += [[c - w / 2, 0], [c, 0.9], [c + w / 2, 0]]
    return {"color": [[0, 0.2, 0.4, 1.0], [65535, 1.0, 0.8, 0.2]], "opacity": opacity,
            "unit_distance": unit_distance}


def bench_scenes(volumes: dict[str, BenchVolume]) -> list[BenchScene]:
    ct, mri = volumes["ct_phantom"], volumes["mri_ch2"]
    ct_tf = {"color": [[-1000, 0, 0, 0], [-100, 0.8, 0.45, 0.3], [100, 0.95, 0.75, 0.6], [300, 1, 1, 0.95]],
             "opacity": [[-1000, 0], [-200, 0], [20, 0.02], [80, 0.03], [250, 0.3], [1200, 0.8]],
             "unit_distance": 1.0}
    mri_tf = {"color": [[0, 0, 0, 0], [60, 0.9, 0.6, 0.5], [120, 1, 0.9, 0.8], [255, 1, 1, 1]],
              "opacity": [[0, 0], [30, 0], [70, 0.05], [140, 0.15], [255, 0.5]], "unit_distance": 1.0}
    mip_tf = {"color": [[-1000, 0, 0, 0], [1800, 1, 1, 1]], "opacity": [[-1000, 0], [1800, 1]]}
    iso_tf = {"color": [[0, 0.95, 0.9, 0.8]], "opacity": [[0, 1]]}
    cam_ct, cam_mri = camera_for(ct), camera_for(mri)
    return [
        BenchScene("ct_composite", "ct_phantom", {"camera": cam_ct, "transfer_function": ct_tf}),
        BenchScene("ct_composite_shaded", "ct_phantom",
                   {"camera": cam_ct, "transfer_function": ct_tf, "shading": SHADING}),
        BenchScene("ct_mip", "ct_phantom", {"camera": cam_ct, "transfer_function": mip_tf, "mode": "mip"}),
        BenchScene("ct_iso_bone", "ct_phantom",
                   {"camera": cam_ct, "transfer_function": iso_tf, "mode": "isosurface", "iso_value": 300.0,
                    "shading": SHADING}),
        BenchScene("mri_composite", "mri_ch2", {"camera": cam_mri, "transfer_function": mri_tf}),
        BenchScene("mri_composite_shaded", "mri_ch2",
                   {"camera": cam_mri, "transfer_function": mri_tf, "shading": SHADING}),
        BenchScene("mri_iso_skin", "mri_ch2", {"camera": cam_mri, "transfer_function": iso_tf,
                                               "mode": "isosurface", "iso_value": 60.0, "shading": SHADING}),
    ] + ([BenchScene("u16_spikes", "linear_u16", {"camera": camera_for(volumes["linear_u16"], distance=1.6),
                                                  "transfer_function": spike_tf()})]
         if "linear_u16" in volumes else [])
