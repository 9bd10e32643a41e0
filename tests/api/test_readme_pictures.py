"""The README's pictures are what their Scene JSON gives (README: "each scene is beside its picture as JSON").

Each picture docs/demo-<name>.png was made by docs/make_pictures.py or docs/make_clinical_pictures.py
through a real service, with its request body written beside it as docs/demo-<name>.json. Here every
cheap one is POSTed again, unchanged, to a service holding the demo head (the segmentation scene gets the
id of docs/demo-segmentation.seg.nrrd uploaded here, as the README tells a reader to do), and the PNG it
returns must be the picture, up to float noise.

Not covered:
- demo-shadows: a shadowed composite at 384 x 384 costs 20-30 s of render time on llvmpipe; its scene is
  demo-light's with `light.shadows` true, and shadows are checked against the reference in
  tests/gl/test_shadows.py;
- docs/demo-slice-*.png (GET /slice, not a Scene; not in the README), docs/screenshot-web.png (a browser
  screenshot of the page), and the benchmark plots (docs/*speed_vs_error.png, docs/rings.png): no Scene JSON.

Tolerance (8-bit levels, the largest over RGB): the pictures were regenerated on 2026-12-17 at a5a497c
and every one then came back bit-identical on llvmpipe; the bounds (max 1, mean < 0.01 / 255) leave room
for a last-bit difference of another driver's float arithmetic, not for a renderer change (before the
regeneration, 148ad3d's exact 8-bit reads had moved demo-composite-side by up to 4 levels, mean 0.159).
What they catch (measured by editing the JSON): demo-mip's fov_deg 30 -> 30.5
moves 296145 values by up to 213 levels; demo-composite-shaded's specular 0.25 -> 0.27 moves 98552 by up
to 5 (mean 0.30).
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient
from PIL import Image

from server.config import Settings
from server.main import create_app

pytestmark = pytest.mark.gl

DOCS = Path(__file__).resolve().parents[2] / "docs"
CHEAP = ["demo-composite-shaded", "demo-composite-side", "demo-mip", "demo-isosurface", "demo-light",
         "demo-crop", "demo-clip", "demo-gradient-opacity", "demo-segmentation"]
MAX_LEVELS = 1  # largest difference in 8-bit levels (see the module docstring)
MEAN_LEVELS = 0.01  # mean difference over all values, in 8-bit levels


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    """A service on a fresh store (the demo head loads itself) with the README's segmentation uploaded."""
    with TestClient(create_app(Settings(data_dir=tmp_path_factory.mktemp("readme") / "data"))) as client:
        (head,) = client.get("/volumes").json()
        seg_file = DOCS / "demo-segmentation.seg.nrrd"
        with open(seg_file, "rb") as f:
            r = client.post("/volumes", files={"file": (seg_file.name, f)})
        assert r.status_code == 201, r.text
        yield client, head["id"], r.json()["id"]


def test_every_scene_json_has_its_picture_and_the_uncovered_one_is_named():
    """The list above is the whole set: a new picture with a Scene JSON joins CHEAP or the docstring."""
    scenes = sorted(p.stem for p in DOCS.glob("demo-*.json"))
    assert sorted([*CHEAP, "demo-shadows"]) == scenes
    for name in scenes:
        assert (DOCS / f"{name}.png").exists(), name
        assert name in (DOCS.parent / "README.md").read_text(), f"{name} is not in the README"


@pytest.mark.parametrize("name", CHEAP)
def test_readme_picture_is_what_its_scene_json_renders(service, name):
    client, head, seg = service
    body = json.loads((DOCS / f"{name}.json").read_text())
    if "labels" in body:
        body["labels"]["volume_id"] = seg  # the label volume of this run, as the README says
    r = client.post(f"/volumes/{head}/render", json=body)
    assert r.status_code == 200, r.text
    got = np.asarray(Image.open(io.BytesIO(r.content)), dtype=np.int16)
    want = np.asarray(Image.open(DOCS / f"{name}.png"), dtype=np.int16)
    assert got.shape == want.shape
    diff = np.abs(got - want)
    assert diff.max() <= MAX_LEVELS and diff.mean() < MEAN_LEVELS, (
        f"{name}: {int((diff > 0).sum())} values differ, by up to {diff.max()} levels (mean "
        f"{diff.mean():.3f}): the picture is not what docs/{name}.json gives (regenerate it with "
        "docs/make_pictures.py or docs/make_clinical_pictures.py if the renderer changed on purpose)")
