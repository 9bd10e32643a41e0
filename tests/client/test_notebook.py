"""docs/notebooks/turntable.ipynb, executed cell by cell by a real IPython kernel against the service."""

from __future__ import annotations

from pathlib import Path

import imageio.v3 as iio
import nbformat
import numpy as np
from nbclient import NotebookClient

from tests.client.conftest import TOKEN

NOTEBOOK = Path(__file__).resolve().parents[2] / "docs" / "notebooks" / "turntable.ipynb"


def test_turntable_notebook_runs_and_writes_the_movie(service, tmp_path, monkeypatch):
    monkeypatch.setenv("VOXCAST_URL", service.url)  # the kernel inherits this process's environment
    monkeypatch.setenv("VOXCAST_TOKEN", TOKEN)
    monkeypatch.setenv("VOXCAST_NOTEBOOK_OUT", str(tmp_path))
    monkeypatch.setenv("JUPYTER_PLATFORM_DIRS", "1")
    nb = nbformat.read(NOTEBOOK, as_version=4)
    NotebookClient(nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}).execute()

    outputs = [o for cell in nb.cells if cell.cell_type == "code" for o in cell.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    images = [o for o in outputs if "image/png" in o.get("data", {})]
    assert len(images) == 2  # the composite frame and the MIP side view, shown inline
    frames = np.stack(list(iio.imiter(tmp_path / "spin.mp4")))
    assert frames.shape == (36, 256, 256, 3)
    assert np.abs(frames[9].astype(int) - frames[0]).mean() > 1  # a quarter turn changes the picture
    assert any("video/mp4" in o.get("data", {}).get("text/html", "") for o in outputs)
