"""POST /volumes/{id}/pick: what lies under image points of a Scene (the world point, value and label).

Computed on the CPU by the reference's float64 march (server/core/pick.py) at the sample distance the
render would use (the scene's, or the service's default): no GL, so picks never wait behind frames, and
the contract's tolerance (distance off by at most the sample distance) holds by construction.
"""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.concurrency import run_in_threadpool

from server.api.deps import SettingsDep, StoreDep
from server.api.domain_schemas import Picks
from server.api.schemas import PickRequest, error_responses
from server.core.domain import check_domain
from server.core.pick import pick
from server.render.plan import default_sample_distance

router = APIRouter(tags=["render"])


@router.post("/volumes/{volume_id}/pick", response_model=Picks,
             summary="The world point, value and label under image points of a scene (v2)",
             responses=error_responses(401, 404, 413, 422, 503))
async def pick_points(volume_id: str, body: PickRequest, store: StoreDep, settings: SettingsDep):
    scene = body.scene.to_core()
    # off the event loop: the object store may fetch the volume
    volume = (await run_in_threadpool(store.get, volume_id)).at_frame(scene.frame)
    label_volume = (await run_in_threadpool(store.get, scene.labels.volume_id)
                    if scene.labels is not None else None)
    step = scene.sample_distance or default_sample_distance(volume, settings.max_samples_per_ray)

    def work():
        check_domain(scene, volume.dims, label_volume)
        labels = None
        if label_volume is not None:
            chosen = label_volume.at_frame(scene.labels.frame)
            labels = (chosen.data, chosen.geometry)
        return pick(volume.data, volume.geometry, scene, body.pixels, step, labels)

    return {"picks": await run_in_threadpool(work)}
