"""How precisely the GL driver's hardware trilinear filter interpolates each texture format the renderer
uploads volumes in: `python -m bench.texture_filter [positions]`.

One cell (a 2 x 2 x 2 texture) is read with `texture()` at `positions` points spread over the cell (default
8192; a deterministic 3-D sequence, every weight fractional) into a float32 framebuffer, for each of the
256 ways to set its eight corners to 0 or the format's top value; each value is compared, in float64, with
the exact trilinear interpolation at the position the shader used. Errors are fractions of the step between
0 and the top value (for 8-bit data a step of 255 data units). The renderer relies on the result: the
isosurface re-checks R8 samples within ISO_FILTER_MARGIN_8BIT of the level with exact values
(server/render/plan.py), and tests/gl/test_texture_filter.py keeps the R8 error inside that margin.
"""

from __future__ import annotations

import sys

import numpy as np

# name -> (moderngl dtype, numpy dtype of the texels, the top value: 1.0 once normalised)
FORMATS = {
    "R8 (uint8, int8)": ("f1", np.uint8, 255),
    "R16 (uint16, int16)": ("nu2", np.uint16, 65535),
    "R16F (corner texture)": ("f2", np.float16, 1),
    "R32F (float32)": ("f4", np.float32, 1),
}

VERTEX = """#version 330
in vec2 pos;
void main() { gl_Position = vec4(pos, 0.0, 1.0); }
"""
# position k of n: (t, frac(37.17 t + 0.13), frac(91.31 t + 0.71)) with t = (k + 0.5) / n, inside the cell
# whose corners are the texel centres 0.25 and 0.75; the colour's gba is the position, as the shader had it
FRAGMENT = """#version 330
uniform sampler3D tex;
uniform int n;
out vec4 colour;
void main() {
    float t = gl_FragCoord.x / float(n);
    vec3 p = vec3(t, fract(t * 37.17 + 0.13), fract(t * 91.31 + 0.71));
    colour = vec4(texture(tex, 0.25 + 0.5 * p).r, p);
}
"""


def trilinear(corners: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Exact trilinear values of a (z, y, x) 2 x 2 x 2 cell at positions p (N, 3) = (x, y, z) in [0, 1]."""
    w = [np.stack([1 - p[:, a], p[:, a]]) for a in range(3)]  # per axis: weights of corner 0 and 1
    return np.einsum("kji,kn,jn,in->n", corners, w[2], w[1], w[0])


def filter_errors(ctx, positions: int = 8192) -> dict[str, dict[str, float]]:
    """{format: {"max": ..., "rms": ...}} of |filtered - exact| / step over every 0 / top corner pattern."""
    prog = ctx.program(vertex_shader=VERTEX, fragment_shader=FRAGMENT)
    quad = ctx.buffer(np.array([-1, -1, 1, -1, -1, 1, 1, 1], dtype="f4").tobytes())
    vao = ctx.vertex_array(prog, [(quad, "2f", "pos")])
    fbo = ctx.framebuffer(color_attachments=[ctx.texture((positions, 1), 4, dtype="f4")])
    prog["tex"], prog["n"] = 0, positions
    out = {}
    try:
        for name, (mgl_dtype, np_dtype, top) in FORMATS.items():
            worst, sq = 0.0, 0.0
            for pattern in range(256):
                bits = np.array([(pattern >> b) & 1 for b in range(8)], dtype=np.float64).reshape(2, 2, 2)
                tex = ctx.texture3d((2, 2, 2), 1, (bits * top).astype(np_dtype).tobytes(), dtype=mgl_dtype,
                                    alignment=1)
                tex.filter = (ctx.LINEAR, ctx.LINEAR)
                tex.use(0)
                fbo.use()
                fbo.clear()
                vao.render(ctx.TRIANGLE_STRIP)
                tex.release()
                px = np.frombuffer(fbo.read(components=4, dtype="f4"), dtype=np.float32).astype(np.float64)
                px = px.reshape(positions, 4)
                err = np.abs(px[:, 0] - trilinear(bits, px[:, 1:]))
                worst, sq = max(worst, float(err.max())), sq + float(np.sum(err**2))
            out[name] = {"max": worst, "rms": (sq / (256 * positions)) ** 0.5}
    finally:
        for obj in (fbo, vao, quad, prog):
            obj.release()
    return out


def main(argv: list[str]) -> int:
    from server.render.gl_thread import create_context

    positions = int(argv[0]) if argv else 8192
    ctx = create_context()
    try:
        errors = filter_errors(ctx, positions)
        print(f"{ctx.info['GL_RENDERER']} | {ctx.info['GL_VERSION']}; {positions} positions in one cell, "
              "256 corner patterns")
        print(f"{'format':24} {'max error / step':>17} {'RMS / step':>11} {'max, 8-bit data units':>22}")
        for name, e in errors.items():
            print(f"{name:24} {e['max']:17.2e} {e['rms']:11.2e} {e['max'] * 255:22.3f}")
    finally:
        ctx.release()
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
