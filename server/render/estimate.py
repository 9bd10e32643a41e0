"""The companion frame of the error estimate (server/core/error_estimate.py has the method): planned here,
no GL, so the API and the bench draw the same one."""

from __future__ import annotations

import dataclasses

from server.config import Settings
from server.core.error_estimate import HALF_STEP
from server.core.scene import Scene
from server.errors import InvalidRequest
from server.render.plan import RenderPlan, build_plan
from server.volumes.model import Volume


def companion_plan(scene: Scene, volume: Volume, settings: Settings, plan: RenderPlan,
                   label_volume: Volume | None = None) -> tuple[RenderPlan, float]:
    """(the companion's plan, ratio = the frame's sample distance / the companion's): the same scene at
    half the step (at twice it when half is over the service's limits), at full resolution, without early
    termination."""
    refused = None
    for ratio in (HALF_STEP, 1.0 / HALF_STEP):
        companion = dataclasses.replace(scene, sample_distance=plan.sample_distance / ratio, quality="still",
                                        resolution_scale=1.0, estimate_error=False)
        try:
            other = build_plan(companion, volume, settings, label_volume)
        except InvalidRequest as exc:  # half the step is over a limit: twice the step is not
            refused = exc
            continue
        return dataclasses.replace(other, termination=0.0), ratio
    raise InvalidRequest(f"estimate_error: no companion frame fits this service's limits ({refused})")
