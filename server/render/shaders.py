"""Shader sources: the #include loader and error messages that name file:line.

GLSL's `#line N S` takes a source-string NUMBER, not a file name, so the loader numbers the files it
includes (0 = the entry file) and rewrites compile logs back to `shaders/<file>:<line>`, for both Mesa's
`0:12(5): error` and NVIDIA's `0(12) : error` forms. Mesa reports some errors (inside expressions) with
source-string 0 whatever `#line` said, so the file number is ALSO carried in the line number: line L of
file F is numbered F * LINE_BASE + L, and the log's line alone tells file and line. Specialisation #defines
are inserted right after the entry file's `#version` line. No moderngl here: programs are built and cached in
programs.py; which variants exist is server/render/binding.py's.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

SHADER_DIR = Path(__file__).resolve().parents[2] / "shaders"
_INCLUDE = re.compile(r'^\s*#\s*include\s+"([^"]+)"\s*$')
_MESA = re.compile(r"\b(\d+):(\d+)\((\d+)\)")
_NVIDIA = re.compile(r"\b(\d+)\((\d+)\) :")
LINE_BASE = 10000  # shader files stay below this many lines


class ShaderError(RuntimeError):
    """A shader failed to load or compile; the message names shaders/<file>:<line>."""


@dataclass(frozen=True)
class ShaderSource:
    text: str
    files: tuple[str, ...]  # source-string number -> path relative to SHADER_DIR

    def annotate(self, log: str) -> str:
        """Rewrite a driver's compile log so locations read shaders/<file>:<line>."""

        def where(src: str, line: str) -> str:
            k, n = int(src), int(line)
            if n >= LINE_BASE:
                k, n = divmod(n, LINE_BASE)
            return f"shaders/{self.files[k]}:{n}" if k < len(self.files) else f"{src}:{line}"

        log = _MESA.sub(lambda m: f"{where(m.group(1), m.group(2))}({m.group(3)})", log)
        return _NVIDIA.sub(lambda m: f"{where(m.group(1), m.group(2))} :", log)


def load(entry: str, defines: dict[str, str | int] | None = None, root: Path = SHADER_DIR) -> ShaderSource:
    """The entry file with its #includes resolved (each file once) and `defines` after #version."""
    files: list[str] = [entry]
    out: list[str] = []

    def read(rel: str) -> list[str]:
        path = (root / rel).resolve()
        if root.resolve() not in path.parents:
            raise ShaderError(f"shader include {rel!r} leaves {root}")
        try:
            return path.read_text().splitlines()
        except OSError as exc:
            raise ShaderError(f"cannot read shader {rel!r}: {exc}") from None

    def emit(lines: list[str], number: int, first: int = 1) -> None:
        for lineno, line in enumerate(lines, start=first):
            m = _INCLUDE.match(line)
            if not m:
                out.append(line)
                continue
            inc = m.group(1)
            if inc in files:  # included once; the line stays a comment to keep numbering
                out.append(f"// (already included) {inc}")
                continue
            files.append(inc)
            sub = read(inc)
            if sub and sub[0].lstrip().startswith("#version"):
                raise ShaderError(f"shaders/{inc}:1: an included file must not declare #version")
            k = len(files) - 1
            out.append(f"#line {k * LINE_BASE + 1} {k}")
            emit(sub, k)
            out.append(f"#line {number * LINE_BASE + lineno + 1} {number}")

    lines = read(entry)
    if not lines or not lines[0].startswith("#version"):
        raise ShaderError(f"shaders/{entry}:1: an entry shader must start with #version")
    out.append(lines[0])
    for k, v in sorted((defines or {}).items()):
        out.append(f"#define {k} {v}")
    out.append("#line 2 0")
    emit(lines[1:], 0, first=2)
    return ShaderSource("\n".join(out) + "\n", tuple(files))
