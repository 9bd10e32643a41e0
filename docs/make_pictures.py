"""Render the README's pictures of the demo head through the public HTTP API (a real `voxcast serve`).

    .venv/bin/python docs/make_pictures.py      # writes docs/demo-*.png and prints each render time
    .venv/bin/python docs/make_pictures.py --only demo-light,demo-shadows   # just these scenes

Each picture's scene is written next to it as JSON, so a reader can POST it and get the same bytes.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import httpx

from bench.service import Service

HERE = Path(__file__).parent
CAM = {"position": [0, 420, 40], "target": [0, -17, 19], "up": [0, 0, 1], "fov_deg": 30}
SIDE = {"position": [-420, -17, 40], "target": [0, -17, 19], "up": [0, 0, 1], "fov_deg": 30}
SKIN = {"color": [[0, 0.0, 0.0, 0.0], [50, 0.75, 0.5, 0.4], [120, 0.95, 0.8, 0.7], [254, 1, 1, 1]],
        "opacity": [[0, 0], [35, 0], [60, 0.25], [254, 0.9]]}
BRAIN = {"color": [[0, 0, 0, 0], [80, 0.55, 0.4, 0.35], [140, 1.0, 0.9, 0.8], [254, 1, 1, 1]],
         "opacity": [[0, 0], [90, 0], [110, 0.05], [150, 0.6], [254, 0.9]]}
GREY = {"color": [[0, 0, 0, 0], [254, 1, 1, 1]], "opacity": [[0, 0], [254, 1]]}
SHADE = {"ambient": 0.25, "diffuse": 0.7, "specular": 0.25, "shininess": 24}

LIGHT = [0.95, -0.15, -0.25]  # grazing: from one side of the face (world -x), a little above and in front

SCENES = {
    "demo-composite-shaded": {"camera": CAM, "transfer_function": SKIN, "shading": SHADE},
    "demo-composite-side": {"camera": SIDE, "transfer_function": BRAIN, "shading": SHADE},
    "demo-mip": {"camera": SIDE, "transfer_function": GREY, "mode": "mip"},
    "demo-isosurface": {"camera": CAM, "transfer_function": SKIN, "mode": "isosurface", "iso_value": 45,
                        "shading": SHADE},
    # issue 19: the same directional light without and with shadows (README, side by side)
    "demo-light": {"camera": CAM, "transfer_function": SKIN, "shading": SHADE,
                   "light": {"direction": LIGHT, "shadows": False}},
    "demo-shadows": {"camera": CAM, "transfer_function": SKIN, "shading": SHADE,
                     "light": {"direction": LIGHT, "shadows": True}},
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default="", help="comma-separated picture names (default: all, and the slices)")
    only = [n for n in ap.parse_args().only.split(",") if n]
    with Service(Path(tempfile.mkdtemp()) / "data") as svc:
        (vol,) = httpx.get(svc.url + "/volumes").json()
        for name, scene in SCENES.items():
            if only and name not in only:
                continue
            body = {"width": 384, "height": 384, **scene, "format": "png"}
            r = httpx.post(f"{svc.url}/volumes/{vol['id']}/render", json=body, timeout=300)
            r.raise_for_status()
            (HERE / f"{name}.png").write_bytes(r.content)
            (HERE / f"{name}.json").write_text(json.dumps(body, indent=1) + "\n")
            print(f"{name}: {r.headers['server-timing']}")
        for axis, name in (("k", "axial"), ("j", "coronal"), ("i", "sagittal")) if not only else ():
            r = httpx.get(f"{svc.url}/volumes/{vol['id']}/slice", params={"axis": axis, "threshold": 150})
            (HERE / f"demo-slice-{name}.png").write_bytes(r.content)


if __name__ == "__main__":
    main()
