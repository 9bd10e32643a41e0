"""The layer rules (pyproject.toml, [tool.importlinter]) hold: `lint-imports` passes on the tree, and it
does catch an upward import."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def lint_imports(cwd: Path, env: dict | None = None) -> subprocess.CompletedProcess:
    exe = shutil.which("lint-imports", path=str(Path(sys.executable).parent))
    assert exe, f"lint-imports is not installed beside {sys.executable}: pip install -e '.[test]'"
    return subprocess.run([exe, "--no-cache"], capture_output=True, text=True, cwd=cwd, env=env, timeout=300)


def test_the_layer_contracts_are_kept():
    out = lint_imports(ROOT)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-2000:]
    assert "0 broken" in out.stdout and "5 kept" in out.stdout


def test_an_upward_import_breaks_them(tmp_path):
    """A copy of the package where core imports the API: the contracts must fail, naming it."""
    shutil.copytree(ROOT / "server", tmp_path / "server",
                    ignore=shutil.ignore_patterns("__pycache__", "demo"))
    shutil.copytree(ROOT / "bench", tmp_path / "bench", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    camera = tmp_path / "server" / "core" / "camera.py"
    camera.write_text(camera.read_text() + "\nfrom server.api import schemas  # noqa: E402,F401\n")
    import os

    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    out = lint_imports(tmp_path, env)
    assert out.returncode != 0
    assert "server.core.camera -> server.api.schemas" in out.stdout
