"""The companion frame of the error estimate (server/core/error_estimate.py has the method): planned here,
no GL, so the API and the bench draw the same one."""

from __future__ import annotations

import dataclasses

from server.config import Settings
from server.core.error_estimate import ErrorModel, error_model
from server.core.scene import Scene
from server.errors import InvalidRequest
from server.render.plan import RenderPlan, build_plan
from server.volumes.model import Volume


def plan_error_model(plan: RenderPlan) -> ErrorModel:
    """The error model of the plan's mode (shaded or not)."""
    return error_model(plan.mode, plan.shading is not None)


def companion_plan(scene: Scene, volume: Volume, settings: Settings, plan: RenderPlan,
                   label_volume: Volume | None = None) -> tuple[RenderPlan, float]:
    """(the companion's plan, ratio = the frame's sample distance / the companion's): the same scene at
    the mode's finer step (d / 2; the isosurface d / 8), the finest of its halvings that fits the service's
    limits, else twice the step; at full resolution, without early termination."""
    refused = None
    for ratio in plan_error_model(plan).ratios():
        companion = dataclasses.replace(scene, sample_distance=plan.sample_distance / ratio, quality="still",
                                        resolution_scale=1.0, estimate_error=False)
        try:
            other = build_plan(companion, volume, settings, label_volume)
        except InvalidRequest as exc:  # that step is over a limit: try a coarser one
            refused = exc
            continue
        return dataclasses.replace(other, termination=0.0), ratio
    raise InvalidRequest(f"estimate_error: no companion frame fits this service's limits ({refused})")
