"""The client is its own light distribution: it imports without the service, GL or a web framework."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

CLIENT = Path(__file__).resolve().parents[2] / "client"


def test_client_imports_where_the_service_gl_and_fastapi_are_missing():
    blocked = [
        "server",
        "fastapi",
        "starlette",
        "uvicorn",
        "moderngl",
        "glcontext",
        "anywidget",
        "PIL",
        "imageio",
        "nibabel",
        "tqdm",
    ]
    code = (
        "import sys\n"
        f"for name in {blocked!r}: sys.modules[name] = None  # importing any of them now fails\n"
        "import voxcast.client as vc\n"
        "s = vc.Scene(camera=vc.Camera(position=(0, 9, 0), target=(0, 0, 0)),\n"
        "             transfer_function=vc.TransferFunction(color=[(0, 1, 1, 1)], opacity=[(0, 1)]))\n"
        "vc.Client('http://127.0.0.1:9').close()\n"
        "print(s.with_(width=8).to_json()['width'])\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and out.stdout.strip() == "8", out.stderr


def test_client_requires_only_httpx_numpy_pydantic():
    meta = tomllib.loads((CLIENT / "pyproject.toml").read_text())["project"]
    assert meta["name"] == "voxcast-client"
    assert sorted(d.split(">")[0] for d in meta["dependencies"]) == ["httpx", "numpy", "pydantic"]
