"""The GL thread: order, bounded queue, cancelled work dropped, recovery from GL faults."""

from __future__ import annotations

import asyncio
import threading

import pytest

from server.errors import RendererBusy, RendererUnavailable
from server.render.gl_thread import GLFault, GLThread


@pytest.fixture
def thread():
    made = []
    t = GLThread(queue_size=2, setup=lambda ctx: made.append(ctx) or {"ctx": ctx, "n": len(made)},
                 teardown=lambda state: None)
    t.start()
    t.made = made
    yield t
    t.stop()


def test_runs_on_one_thread_in_order(thread):
    names = [thread.call(lambda ctx: threading.current_thread().name) for _ in range(3)]
    assert names == ["voxcast-gl"] * 3
    assert thread.call(lambda ctx: ctx.info["GL_RENDERER"]) == thread.info["gl_renderer"]
    assert thread.status == "ok"


def test_full_queue_is_busy_not_a_backlog(thread):
    gate = threading.Event()
    first = thread.submit(lambda ctx: gate.wait(10))
    while first.running() is False:
        pass
    thread.submit(lambda ctx: 1)
    thread.submit(lambda ctx: 2)
    with pytest.raises(RendererBusy) as exc:
        thread.submit(lambda ctx: 3)
    assert exc.value.retry_after_s == 1  # the API answers it as Retry-After: 1
    gate.set()
    assert first.result(10) is True


def test_work_cancelled_while_queued_is_never_run(thread):
    gate, ran = threading.Event(), []
    blocker = thread.submit(lambda ctx: gate.wait(10))
    queued = thread.submit(lambda ctx: ran.append("queued"))
    assert queued.cancel()
    gate.set()
    blocker.result(10)
    thread.call(lambda ctx: None)
    assert ran == []


def test_a_client_gone_while_waiting_cancels_its_job(thread):
    gate, ran = threading.Event(), []
    blocker = thread.submit(lambda ctx: gate.wait(10))

    async def scenario():
        async def gone():
            return True

        with pytest.raises(asyncio.CancelledError):
            await thread.run(lambda ctx: ran.append("drawn"), gone=gone, poll_s=0.01)

    asyncio.run(scenario())
    gate.set()
    blocker.result(10)
    thread.call(lambda ctx: None)
    assert ran == []


@pytest.mark.parametrize("fault", ["raise", "moderngl", "flag"])
def test_gl_fault_rebuilds_the_context(thread, fault, monkeypatch):
    import moderngl

    assert thread.state["n"] == 1
    real_error = moderngl.Context.error
    flagged = []

    def one_shot_oom(ctx):  # what a driver reports after an allocation it could not make
        if not flagged:
            flagged.append(1)
            return "GL_OUT_OF_MEMORY"
        return real_error.fget(ctx)

    def broken(ctx):
        if fault == "raise":
            raise GLFault("GL_CONTEXT_LOST")
        if fault == "moderngl":
            raise moderngl.Error("cannot create texture")
        monkeypatch.setattr(moderngl.Context, "error", property(one_shot_oom))

    with pytest.raises(RendererUnavailable, match="restarted"):
        thread.call(broken, timeout=120)
    assert thread.status == "ok" and thread.restarts == 1
    assert thread.state["n"] == 2  # the per-context state was made again, on the new context
    assert thread.call(lambda ctx: ctx.error) == "GL_NO_ERROR"


def test_a_plain_bug_in_a_job_keeps_the_context(thread):
    with pytest.raises(ZeroDivisionError):
        thread.call(lambda ctx: 1 / 0)
    with pytest.raises(ValueError):
        thread.call(lambda ctx: int("x"))
    assert thread.restarts == 0 and thread.status == "ok"


def test_a_render_does_not_hold_the_gil(renderer, gl):
    """While the GL thread waits for a long frame, other Python threads (the event loop) keep running."""
    import time

    import numpy as np

    from server.api.schemas import Scene
    from server.render.plan import build_plan
    from server.volumes.model import Geometry, Volume

    vol = Volume("gil-test", "noise", np.random.default_rng(0).random((48, 48, 48), dtype=np.float32),
                 Geometry())
    scene = Scene.model_validate({
        "width": 256, "height": 256, "sample_distance": 0.02,
        "camera": {"position": [23.5, 150, 23.5], "target": [23.5, 23.5, 23.5], "up": [0, 0, 1]},
        "transfer_function": {"color": [[0, 1, 1, 1]], "opacity": [[0, 0.001], [1, 0.002]]},
    }).to_core()
    plan = build_plan(scene, vol, renderer.settings)
    ticks: list[float] = []
    stop = threading.Event()

    def spin():
        while not stop.is_set():
            ticks.append(time.perf_counter())
            time.sleep(0.001)

    th = threading.Thread(target=spin)
    t0 = time.perf_counter()
    th.start()
    gl.call(lambda ctx: renderer.render(vol, plan), timeout=300)
    t1 = time.perf_counter()
    stop.set()
    th.join()
    gl.call(lambda ctx: renderer.textures.release("gil-test"))
    elapsed = t1 - t0
    assert elapsed > 0.2, "the frame was too quick to tell"
    # A GIL held through the frame stalls every other thread for the frame's whole length (the spinner
    # then ticks a handful of times in seconds). Released, the longest stall is the OS scheduler's, which
    # on a loaded machine reaches tens of milliseconds, never a large part of the frame. The longest gap
    # between ticks is that stall, independent of how many ticks the machine's load allows.
    stamps = [t0, *[t for t in ticks if t <= t1], t1]
    longest = max(b - a for a, b in zip(stamps, stamps[1:]))
    assert longest < min(0.5, elapsed / 4), (longest, elapsed, len(ticks))
