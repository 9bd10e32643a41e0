"""Render the README's pictures of crop, clip planes, gradient opacity and a segmentation of the demo head
through the HTTP API.

    .venv/bin/python docs/make_clinical_pictures.py

Starts a real `voxcast serve` on a fresh data directory (the demo head loads itself), uploads the demo
segmentation docs/demo-segmentation.seg.nrrd (written here from the head on first run: label 1 "brain" =
values >= 100 inside an ellipsoid, label 2 "scalp and skull" = the rest of the head, values >= 35; a 3D
Slicer-style file with segment names and colours), renders each scene and writes it beside its picture
as JSON (docs/demo-crop.json ...). The segmentation scene names the label volume's id of that run:
upload the .seg.nrrd and put its id there to POST it again.
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import httpx
import nibabel as nib
import nrrd
import numpy as np

from bench.service import Service

HERE = Path(__file__).parent
SEG = HERE / "demo-segmentation.seg.nrrd"
CAM = {"position": [260, 330, 190], "target": [0, -17, 19], "up": [0, 0, 1], "fov_deg": 30}
SKIN = {"color": [[0, 0.0, 0.0, 0.0], [50, 0.75, 0.5, 0.4], [120, 0.95, 0.8, 0.7], [254, 1, 1, 1]],
        "opacity": [[0, 0], [35, 0], [60, 0.25], [254, 0.9]]}
FAINT = {"color": SKIN["color"], "opacity": [[0, 0], [35, 0], [60, 0.02], [254, 0.05]]}
DENSE = {"color": SKIN["color"], "opacity": [[0, 0], [35, 0], [60, 0.3], [254, 0.6]]}  # a solid head ...
EDGES = [[0, 0], [8, 0], [30, 1]]  # ... until gradient opacity keeps only where |grad v| is large
SHADE = {"ambient": 0.25, "diffuse": 0.7, "specular": 0.25, "shininess": 24}
CENTRE = [0, -17, 19]


def write_segmentation() -> None:
    img = nib.load(str(HERE.parent / "server" / "demo" / "ch2.nii.gz"))
    v = np.asanyarray(img.dataobj)  # (i, j, k); the affine is a pure translation (1 mm, RAS)
    i, j, k = np.meshgrid(*(np.arange(n) for n in v.shape), indexing="ij")
    x, y, z = (c + o for c, o in zip((i, j, k), img.affine[:3, 3]))
    inner = ((x / 68) ** 2 + ((y + 17) / 88) ** 2 + ((z - 22) / 66) ** 2) <= 1
    lab = np.zeros(v.shape, np.uint8)
    lab[v >= 35] = 2
    lab[(v >= 100) & inner] = 1
    header = {
        "space": "right-anterior-superior", "space directions": np.eye(3), "space origin": img.affine[:3, 3],
        "Segment0_ID": "brain", "Segment0_Name": "brain", "Segment0_Color": "0.86 0.32 0.26",
        "Segment0_LabelValue": "1", "Segment0_Layer": "0",
        "Segment1_ID": "scalp", "Segment1_Name": "scalp and skull", "Segment1_Color": "0.95 0.85 0.7",
        "Segment1_LabelValue": "2", "Segment1_Layer": "0",
    }
    nrrd.write(str(SEG), lab, header, compression_level=9)


def scenes(seg_id: str) -> dict:
    return {
        "demo-crop": {"camera": CAM, "transfer_function": SKIN, "shading": SHADE,
                      "crop": {"min": [0, 0, 0], "max": [180, 108, 180]}},  # y <= -17: the face is off
        "demo-clip": {"camera": CAM, "transfer_function": SKIN, "mode": "isosurface", "iso_value": 45,
                      "shading": SHADE, "clip_planes": [{"point": CENTRE, "normal": [-0.55, -0.7, -0.45]}]},
        "demo-gradient-opacity": {"camera": CAM, "transfer_function": DENSE, "shading": SHADE,
                                  "gradient_opacity": EDGES,
                                  "clip_planes": [{"point": CENTRE, "normal": [-1, 0, 0]}]},
        "demo-segmentation": {"camera": CAM, "transfer_function": FAINT, "shading": SHADE,
                              "clip_planes": [{"point": CENTRE, "normal": [-1, 0, 0]}],
                              "labels": {"volume_id": seg_id, "segments": [
                                  {"label": 1, "color": [0.86, 0.32, 0.26], "opacity": 0.35}]}},
    }


def main() -> None:
    if not SEG.exists():
        write_segmentation()
    with Service(Path(tempfile.mkdtemp()) / "data") as svc:
        (vol,) = httpx.get(svc.url + "/volumes").json()
        with open(SEG, "rb") as f:
            seg = httpx.post(svc.url + "/volumes", files={"file": (SEG.name, f)}, timeout=120).json()
        print("segments:", seg["segments"])
        for name, scene in scenes(seg["id"]).items():
            body = {"width": 384, "height": 384, **scene, "format": "png"}
            r = httpx.post(f"{svc.url}/volumes/{vol['id']}/render", json=body, timeout=300)
            r.raise_for_status()
            (HERE / f"{name}.png").write_bytes(r.content)
            (HERE / f"{name}.json").write_text(json.dumps(body, indent=1) + "\n")
            print(f"{name}: {r.headers['server-timing']} ({r.headers['x-render-variant']})")


if __name__ == "__main__":
    main()
