"""The reference renderer's shadows: the light's transmittance T_L(x) towards a directional light.

The shadow rays are the primary rays' machinery pointed at the light: half-lines from a sample towards L,
cut by the scene's domain (server/core/reference_rays.domain_rays) and integrated by the composite or
isosurface rules of server/core/reference_modes.py with the scene's own material.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from server.core.domain import LabelField, Pieces
from server.core.reference_modes import Look, composite_sums, iso_hits
from server.core.reference_rays import Rays, camera_basis, domain_rays
from server.core.reference_tf import FieldRef, TransferFunctionRef, light_vectors
from server.core.scene import Scene
from server.volumes.model import Geometry


class Shadow:
    """The light's transmittance T_L(x) along the half-line x + s L, s > 0, through the scene's domain.

    Composite: exp(-integral sigma) with the scene's own extinction (TF, gradient opacity, segments; crop,
    clip planes and masks cut the half-line exactly, server/core/domain.py), by the same midpoint rule as
    the primary rays at `step` (second order; tests/unit/test_shadows.py shows it converge). Isosurface: 0
    when the half-line meets a domain point with v >= iso_value at s > 0 (the primary rays' search and
    bisection from s = START_EPS voxels), else 1.
    """

    START_EPS = 1e-6  # voxels (of the smallest spacing) past x where the isosurface's half-line starts

    def __init__(self, field: FieldRef, geometry: Geometry, tf: TransferFunctionRef, scene: Scene,
                 step: float,
                 label_field: LabelField | None) -> None:
        self.field, self.geometry, self.tf = field, geometry, tf
        self.step, self.label_field = step, label_field
        self.light = light_vectors(scene, camera_basis(scene.camera)[0])[0]
        # the extinction alone, with the scene's domain and looks: an unshaded absorption composite
        self.scene = dataclasses.replace(scene, volume_model="absorption", shading=None, light=None)
        self.eps = self.START_EPS * float(min(geometry.spacing))

    def _rays(self, p_index: np.ndarray, offset: float) -> tuple[Pieces, Rays | None]:
        flat = p_index.reshape(-1, 3)
        o_w = self.geometry.index_to_world(flat) + offset * self.light
        d_w = np.broadcast_to(self.light, o_w.shape).copy()
        return domain_rays(self.field, self.geometry, self.scene, o_w, d_w, self.step, self.label_field)

    def transmittance(self, p_index: np.ndarray) -> np.ndarray:
        """T_L at index points (..., 3) -> (...)."""
        pieces, ray = self._rays(p_index, 0.0)
        tau = np.zeros(int(np.prod(p_index.shape[:-1])))
        if ray is not None:
            look = Look(self.scene, pieces.segment)
            _col, t = composite_sums(self.field, self.tf, self.scene, ray, None, look)
            np.add.at(tau, pieces.ray, t)
        return np.exp(-tau).reshape(p_index.shape[:-1])

    def visibility(self, p_index: np.ndarray) -> np.ndarray:
        """1 where the half-line from each index point (..., 3) towards L meets no v >= iso_value, else 0."""
        pieces, ray = self._rays(p_index, self.eps)
        vis = np.ones(int(np.prod(p_index.shape[:-1])))
        if ray is not None:
            blocked = np.isfinite(iso_hits(self.field, self.scene, ray))
            vis[pieces.ray[blocked]] = 0.0
        return vis.reshape(p_index.shape[:-1])
