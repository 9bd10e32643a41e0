"""`Viewer`: a Jupyter widget (anywidget) showing a volume rendered by a running voxcast service.

The browser side (`widget.js`) talks to the service directly, as the service's own web page does: frames
do not pass through the kernel. So the service must allow the notebook's origin by CORS
(`VOXCAST_CORS_ORIGINS='["http://127.0.0.1:8888"]'` for a local JupyterLab), and the URL must be one the
browser can reach (`browser_url=` when the kernel sees the service under another name). The client's
token is handed to the browser in the widget's state: anyone who can read the notebook's widget state
(a saved notebook with widget state, a shared session) can read it.

Dragging orbits the camera around its target (shift- or right-drag pans, the wheel zooms); while the
pointer moves the page asks for `quality: "interactive"` JPEG frames, one request in flight at a time
with the newest state sent next, and a still frame in the scene's own format when it stops. The scene
is a synchronised attribute: `viewer.scene` is a `Scene` the browser updates at the end of each gesture,
and assigning one (`viewer.scene = viewer.scene.with_(mode="mip")`) re-renders. The preset picker lists
the service's transfer-function presets; choosing one sets `viewer.preset`, and the kernel builds the
transfer function for the volume (the same `Preset.build` as `Client.scene`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import anywidget
import traitlets

from voxcast.client.client import Client
from voxcast.client.scene import Scene
from voxcast.client.volume import Volume

HERE = Path(__file__).parent


def _scene_to_json(scene: Scene | None, _widget) -> dict | None:
    return None if scene is None else scene.model_dump(mode="json", exclude_none=True)


def _scene_from_json(data: dict | None, _widget) -> Scene | None:
    return None if data is None else Scene.model_validate(data)


class Viewer(anywidget.AnyWidget):
    _esm = HERE / "widget.js"
    _css = HERE / "widget.css"

    url = traitlets.Unicode().tag(sync=True)
    token = traitlets.Unicode("").tag(sync=True)
    volume_id = traitlets.Unicode().tag(sync=True)
    scene = traitlets.Instance(Scene).tag(sync=True, to_json=_scene_to_json, from_json=_scene_from_json)
    presets = traitlets.List(traitlets.List(traitlets.Unicode())).tag(sync=True)  # [[key, display name]]
    preset = traitlets.Unicode("").tag(sync=True)
    interactive_format = traitlets.Enum(["jpeg", "webp", "png"], "jpeg").tag(sync=True)
    status = traitlets.Unicode("").tag(sync=True)  # the browser's last render: timing or the service's error

    def __init__(
        self,
        client: Client,
        volume: Volume | str,
        scene: Scene | dict | None = None,
        *,
        preset: str | None = None,
        browser_url: str | None = None,
        **scene_fields: Any,
    ):
        """`scene` defaults to `client.scene(volume, preset or "mr-default", **scene_fields)`; a given
        scene gets `scene_fields` applied."""
        vol = volume if isinstance(volume, Volume) else client.get(volume)
        self._client, self._volume = client, vol
        if scene is None:
            scene = client.scene(vol, preset or "mr-default", **scene_fields)
        else:
            scene = Scene.model_validate(scene) if isinstance(scene, dict) else scene
            scene = scene.with_(**scene_fields) if scene_fields else scene
        presets = [[p.key, p.name] for p in client.presets()]
        super().__init__(
            url=browser_url or client.url,
            token=client.token or "",
            volume_id=vol.id,
            scene=scene,
            presets=presets,
            preset=preset or "",
        )

    @property
    def volume(self) -> Volume:
        return self._volume

    @traitlets.observe("preset")
    def _apply_preset(self, change) -> None:
        if not change["new"]:
            return
        tf, mode, shading = self._client.preset(change["new"]).build(self._volume)
        self.scene = self.scene.with_(
            transfer_function=tf, shading=shading, **({"mode": mode} if mode else {})
        )
