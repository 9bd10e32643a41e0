"""GL test fixtures: one GLThread + Renderer for the session, and a GL error check around every test.

GL tests run on whatever EGL gives (Mesa llvmpipe in CI) and never skip: no context is a failure.
"""

from __future__ import annotations

import pytest

from server.config import Settings
from server.render.gl_thread import GLThread
from server.render.renderer import Renderer


def pytest_collection_modifyitems(items):
    for item in items:
        if "tests/gl/" in str(item.path).replace("\\", "/"):
            item.add_marker(pytest.mark.gl)


@pytest.fixture(scope="session")
def gl_settings(tmp_path_factory) -> Settings:
    return Settings(data_dir=tmp_path_factory.mktemp("gl-data"), demo_volume=False)


@pytest.fixture(scope="session")
def gl(gl_settings):
    thread = GLThread(queue_size=4, device_index=gl_settings.gl_device)
    thread.start()
    yield thread
    thread.stop()


@pytest.fixture(scope="session")
def renderer(gl, gl_settings):
    r = gl.call(lambda ctx: Renderer(ctx, gl_settings), timeout=120)
    yield r
    gl.call(lambda ctx: r.release())


@pytest.fixture(scope="session")
def compute_renderer(gl, gl_settings):
    """A second renderer on the same context running the compute path (VOXCAST_MARCH=compute); its
    programs compile on first use (a service compiles them all at boot: tests/api/test_march.py)."""
    settings = gl_settings.model_copy(update={"march": "compute"})
    r = gl.call(lambda ctx: Renderer(ctx, settings, compile_all=False), timeout=120)
    yield r
    gl.call(lambda ctx: r.release())


@pytest.fixture(autouse=True)
def gl_error_check(gl):
    assert gl.call(lambda ctx: ctx.error) == "GL_NO_ERROR", "a GL error was left over before this test"
    yield
    assert gl.call(lambda ctx: ctx.error) == "GL_NO_ERROR", "this test left a GL error"
