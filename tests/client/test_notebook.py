"""The client's documentation, run: docs/notebooks/turntable.ipynb executed cell by cell by a real IPython
kernel, and the README's Python example, both against the test service."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import imageio.v3 as iio
import nbformat
import numpy as np
from nbclient import NotebookClient
from PIL import Image

from tests.client.conftest import TOKEN

NOTEBOOK = Path(__file__).resolve().parents[2] / "docs" / "notebooks" / "turntable.ipynb"


def test_turntable_notebook_runs_and_writes_the_movie(service, tmp_path, monkeypatch):
    monkeypatch.setenv("VOXCAST_URL", service.url)  # the kernel inherits this process's environment
    monkeypatch.setenv("VOXCAST_TOKEN", TOKEN)
    monkeypatch.setenv("VOXCAST_NOTEBOOK_OUT", str(tmp_path))
    monkeypatch.setenv("JUPYTER_PLATFORM_DIRS", "1")
    nb = nbformat.read(NOTEBOOK, as_version=4)
    NotebookClient(
        nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    ).execute()

    outputs = [o for cell in nb.cells if cell.cell_type == "code" for o in cell.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    images = [o for o in outputs if "image/png" in o.get("data", {})]
    assert len(images) == 2  # the composite frame and the MIP side view, shown inline
    frames = np.stack(list(iio.imiter(tmp_path / "spin.mp4")))
    assert frames.shape == (36, 256, 256, 3)
    assert np.abs(frames[9].astype(int) - frames[0]).mean() > 1  # a quarter turn changes the picture
    assert any("video/mp4" in o.get("data", {}).get("text/html", "") for o in outputs)


def test_readme_python_example_runs_as_written(service, tmp_path):
    """The README's ten lines, pointed at the test service (its URL and token) and run as a script."""
    readme = (NOTEBOOK.parents[2] / "README.md").read_text()
    example = readme.split("## Python", 1)[1].split("```python\n", 1)[1].split("```", 1)[0]
    assert len(example.splitlines()) == 10
    script = example.replace('Client("http://127.0.0.1:8000")', f"Client({service.url!r}, token={TOKEN!r})")
    assert script != example
    out = subprocess.run(
        [sys.executable, "-c", script], cwd=tmp_path, capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert Image.open(tmp_path / "frame.png").size == (256, 256)
    assert np.stack(list(iio.imiter(tmp_path / "spin.mp4"))).shape == (36, 256, 256, 3)
