"""Shader sources: the #include loader, error messages that name file:line, and the variant set.

GLSL's `#line N S` takes a source-string NUMBER, not a file name, so the loader numbers the files it
includes (0 = the entry file) and rewrites compile logs back to `shaders/<file>:<line>`, for both Mesa's
`0:12(5): error` and NVIDIA's `0(12) : error` forms. Mesa reports some errors (inside expressions) with
source-string 0 whatever `#line` said, so the file number is ALSO carried in the line number: line L of
file F is numbered F * LINE_BASE + L, and the log's line alone tells file and line. Specialisation #defines are inserted right after the
entry file's `#version` line. No moderngl here: programs are built and cached in programs.py.
"""

from __future__ import annotations

import itertools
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


# -- the variant set -------------------------------------------------------------------------------
MODES = {
    "composite": "MODE_COMPOSITE",
    "mip": "MODE_MIP",
    "minip": "MODE_MINIP",
    "average": "MODE_AVERAGE",
    "isosurface": "MODE_ISOSURFACE",
}
MODELS = {
    "emission_absorption": "MODEL_EMISSION_ABSORPTION",
    "emission": "MODEL_EMISSION",
    "absorption": "MODEL_ABSORPTION",
}
INTERPOLATIONS = {"linear": "INTERP_LINEAR", "nearest": "INTERP_NEAREST"}


def variant(mode: str, volume_model: str, interpolation: str, shading: bool,
            preintegration: bool = False, exact_values: bool = False) -> dict[str, str | int]:
    """The #defines of a scene, normalised so that fields that do not apply do not make new programs.
    `preintegration` applies to composite's emission_absorption and absorption models only
    (modes/composite.glsl); elsewhere it is dropped. `exact_values` (8-bit data, whose texture filter is
    ~8-bit precise) makes the linear isosurface decide with exact trilinear values (modes/isosurface.glsl)."""
    d: dict[str, str | int] = {"MODE": MODES[mode], "INTERPOLATION": INTERPOLATIONS[interpolation]}
    if mode == "composite":
        d["MODEL"] = MODELS[volume_model]
        shading = shading and volume_model != "absorption"  # absorption shows no colour
        if preintegration and preintegration_applies(mode, volume_model):
            d["PREINTEGRATION"] = 1
    d["SHADING"] = int(shading and mode in ("composite", "isosurface"))
    if exact_values and mode == "isosurface" and interpolation == "linear":
        d["EXACT_VALUES"] = 1
    return d


def corners_variant(defines: dict[str, str | int], itemsize: int) -> dict[str, str | int] | None:
    """The twin of a composite variant that reads the corner texture (GRADIENT_CORNERS, common/volume.glsl;
    the renderer uses it when that texture fits the GPU budget), for data of `itemsize` bytes a sample:
    shaded composites (the exact gradient from 2 fetches; trapezoidal ones exact linear values too), and
    unshaded trapezoidal linear composites of 8-bit data (exact linear values, where llvmpipe's filter has
    ~8-bit weights: 15 % faster at the default step, docs/performance.md; for 16-bit data it measured
    5-14 % slower). None for every other variant (an isosurface takes one gradient per pixel: not worth
    the memory)."""
    if defines.get("MODE") != MODES["composite"]:
        return None
    exact_values = defines["INTERPOLATION"] == INTERPOLATIONS["linear"] and not defines.get("PREINTEGRATION")
    if not defines.get("SHADING") and not (itemsize == 1 and exact_values):
        return None
    return {**defines, "GRADIENT_CORNERS": 1}


def preintegration_applies(mode: str, volume_model: str) -> bool:
    """Pre-integrated segments exist for these (the emission model keeps the trapezoid)."""
    return mode == "composite" and volume_model in ("emission_absorption", "absorption")


def all_variants() -> list[dict[str, str | int]]:
    """Every distinct program a scene can ask for (37 of them: 20, 6 pre-integrated composites, 2 linear
    isosurfaces with exact values for 8-bit data, and the corner-texture twins of the 6 shaded and the 3
    unshaded trapezoidal linear composites)."""
    seen: dict[tuple, dict] = {}
    for mode, model, interp, shading, pre, exact in itertools.product(
        MODES, MODELS, INTERPOLATIONS, (False, True), (False, True), (False, True)
    ):
        d = variant(mode, model, interp, shading, pre, exact)
        for v in (d, corners_variant(d, 1)):
            if v is not None:
                seen.setdefault(tuple(sorted(v.items())), v)
    return list(seen.values())
