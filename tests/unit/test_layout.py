"""The repository's shape: the service package never imports the measurement tools, and their commands are
installed."""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def imported_modules(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
    return names


def test_the_service_package_never_imports_the_measurement_package():
    offenders = {
        str(p.relative_to(ROOT)): sorted(m for m in imported_modules(p) if m == "bench" or m.startswith("bench."))
        for p in (ROOT / "server").rglob("*.py")
    }
    assert {k: v for k, v in offenders.items() if v} == {}
    # and at run time: building the app and its CLI loads nothing from it
    code = ("import sys, server.main; server.main.create_app(); "
            "print(sorted(m for m in sys.modules if m == 'bench' or m.startswith('bench.')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.strip() == "[]"


def test_the_measurement_commands_are_installed_and_answer_help():
    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    assert scripts["voxcast-bench"] == "bench.run:main" and scripts["voxcast-load"] == "bench.load:main"
    for name in ("voxcast-bench", "voxcast-load"):
        exe = shutil.which(name, path=str(Path(sys.executable).parent))
        assert exe, f"{name} is not installed beside {sys.executable}: pip install -e ."
        out = subprocess.run([exe, "--help"], capture_output=True, text=True, check=True, cwd=ROOT)
        assert out.stdout.startswith(f"usage: {name}")
