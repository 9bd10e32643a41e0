"""The repository's shape: the service package never imports the measurement tools, and their commands are
installed."""

from __future__ import annotations

import ast
import re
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
        str(p.relative_to(ROOT)): sorted(m for m in imported_modules(p)
                                         if m == "bench" or m.startswith("bench."))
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


# A path into a sibling folder of the repository (written so that this file does not match itself).
OUTSIDE = re.compile(r"(\.\.|/work)/shared\b|[\"']shared[\"']\s*/")
SKIP_DIRS = {".git", ".venv", "node_modules", "__pycache__", "data", "bench-results", "test-artifacts",
             "build"}


def repository_files() -> list[Path]:
    """The tracked files (git ls-files), or every file outside build and tool folders without git."""
    try:
        out = subprocess.run(["git", "ls-files", "-z"], capture_output=True, check=True, cwd=ROOT).stdout
        return [ROOT / name for name in out.decode().split("\0") if name]
    except (OSError, subprocess.CalledProcessError):
        return [p for p in ROOT.rglob("*") if p.is_file() and not SKIP_DIRS & set(p.relative_to(ROOT).parts)]


def test_no_file_reaches_outside_the_repository():
    """The repository stands alone: code, tests and docs use what it ships (docs/api.md is the API)."""
    files = repository_files()
    assert len(files) > 100 and ROOT / "server" / "main.py" in files
    hits = []
    for path in files:
        try:
            text = path.read_text(encoding="utf-8")
        except (UnicodeDecodeError, FileNotFoundError):
            continue  # binary (pictures, the demo volume), or deleted in the work tree
        hits += [f"{path.relative_to(ROOT)}:{n}: {line.strip()}"
                 for n, line in enumerate(text.splitlines(), 1) if OUTSIDE.search(line)]
    assert hits == []
