"""The tree passes `ruff check` with the rules of pyproject.toml (and client/pyproject.toml): no unused
imports, no undefined names, imports sorted, no line over the house's 110 characters. And the check does
catch one."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def ruff_check(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    exe = shutil.which("ruff", path=str(Path(sys.executable).parent))
    assert exe, f"ruff is not installed beside {sys.executable}: pip install -e '.[test]'"
    return subprocess.run([exe, "check", "--no-cache", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=300)


def test_the_tree_passes_ruff():
    out = ruff_check(".")
    assert out.returncode == 0, out.stdout[-4000:] + out.stderr[-2000:]


def test_an_unused_import_fails_it(tmp_path):
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    (tmp_path / "server").mkdir()
    (tmp_path / "server" / "bad.py").write_text('"""A module with an unused import."""\n\nimport os\n')
    out = ruff_check(".", cwd=tmp_path)
    assert out.returncode != 0
    assert "F401" in out.stdout and "server/bad.py" in out.stdout


def test_a_line_over_the_house_length_fails_it(tmp_path):
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    (tmp_path / "server").mkdir()
    (tmp_path / "server" / "long.py").write_text(f'"""A module with a long line."""\n\nX = "{"x" * 110}"\n')
    out = ruff_check(".", cwd=tmp_path)
    assert out.returncode != 0
    assert "E501" in out.stdout and "server/long.py" in out.stdout
