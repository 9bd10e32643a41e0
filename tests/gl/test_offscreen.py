"""The offscreen targets and the full-screen pass (server/render/offscreen.py) that the renderer, the upscaler
and the tile centring share: a target is kept while its size stays and remade (the old one released) when it
changes; the pass draws its texture over exactly the viewport it is given."""

from __future__ import annotations

import moderngl
import numpy as np

from server.render.offscreen import FloatTarget, ScreenPass


def test_a_target_is_kept_for_its_size_and_remade_for_another(gl):
    def run(ctx):
        # bound again before each release: moderngl rebinds the last bound framebuffer after creating one
        made, bound = [], ctx.fbo or ctx.detect_framebuffer()
        for texture in (True, False):
            target = FloatTarget(ctx, texture=texture, filter=moderngl.LINEAR)
            a = target.framebuffer(20, 10)
            assert target.framebuffer(20, 10) is a and target.nbytes == 20 * 10 * 16
            kind = moderngl.Texture if texture else moderngl.Renderbuffer
            assert isinstance(target.attachment, kind) and target.attachment.dtype == "f4"
            if texture:
                assert target.attachment.filter == (moderngl.LINEAR, moderngl.LINEAR)
                assert not target.attachment.repeat_x and not target.attachment.repeat_y
            b = target.framebuffer(7, 9)
            assert b is not a and b.size == (7, 9) and target.nbytes == 7 * 9 * 16
            b.use()
            b.clear(0.25, 0.5, 0.75, 1.0)  # the new one works after the old one's release
            made.append(np.frombuffer(b.read(components=4, dtype="f4"), np.float32).reshape(9, 7, 4))
            bound.use()
            target.release()
            assert target.nbytes == 0
        return made, ctx.error

    made, error = gl.call(run)
    assert error == "GL_NO_ERROR"
    for pixels in made:
        np.testing.assert_array_equal(pixels, np.broadcast_to([0.25, 0.5, 0.75, 1.0], (9, 7, 4)))


def test_the_copy_pass_draws_its_source_over_the_viewport_only(gl):
    def run(ctx):
        bound = ctx.fbo or ctx.detect_framebuffer()
        rng = np.random.default_rng(5)
        values = rng.random((6, 8, 4), dtype=np.float32)  # GL rows: bottom-up, as drawn
        source = ctx.texture((8, 6), 4, data=values.tobytes(), dtype="f4")
        into = FloatTarget(ctx, texture=False)
        fbo = into.framebuffer(8, 6)
        fbo.use()
        fbo.clear(-1.0, -1.0, -1.0, -1.0)
        copy = ScreenPass(ctx, "copy.frag", sampler="u_source")
        copy.draw(source, 3, fbo, 5, 4, u_from=(2, 1))  # the 5 x 4 pixels from (2, 1) to (0, 0)
        fbo.viewport = (0, 0, 8, 6)
        out = np.frombuffer(fbo.read(components=4, dtype="f4"), np.float32).reshape(6, 8, 4)
        bound.use()
        copy.release(), into.release(), source.release()
        return values, out

    values, out = gl.call(run)
    np.testing.assert_array_equal(out[:4, :5], values[1:5, 2:7])  # exact: a texelFetch copy
    assert (out[4:] == -1).all() and (out[:, 5:] == -1).all()  # nothing outside the viewport
