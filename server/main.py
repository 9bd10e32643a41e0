"""The application: `create_app(settings)` wires the store, the GL thread and the routers; `voxcast` CLI.

Data flows one way: request -> scene -> render thread -> encoder -> response. Shared resources are created
in the lifespan and live on `app.state`; nothing here is a module-level global.
"""

from __future__ import annotations

import argparse
import hashlib
import logging
import socket
from contextlib import asynccontextmanager
from importlib import resources
from pathlib import Path

from fastapi import FastAPI
from fastapi_offline import FastAPIOffline

from server import __version__
from server.api import health, metrics, openapi, pick, render, volumes, web
from server.api.auth import protect
from server.api.errors import install_handlers
from server.config import Settings
from server.errors import StoreUnavailable
from server.middleware import AccessLog, BodyLimit, ReplicaHeader
from server.render.service import RenderService
from server.volumes.store import VolumeStore, open_store

log = logging.getLogger("voxcast")


def load_demo(store: VolumeStore) -> None:
    """Put the embedded demo head into an empty store so a newcomer's first request shows a picture.

    Its id derives from its content, so replicas starting together over one object store store it once."""
    from server.volumes.model import normalize_array, validate_geometry
    from server.volumes.readers import read_volume

    with resources.as_file(resources.files("server") / "demo" / "ch2.nii.gz") as path:
        loaded = read_volume(Path(path), "ch2.nii.gz", {})
    geometry = validate_geometry(loaded.spacing, loaded.origin, loaded.direction)
    data = normalize_array(loaded.data)
    content_id = hashlib.sha256(data.data).hexdigest()[:16]
    store.add("demo: Colin27 T1 head (ch2)", data, geometry, volume_id=content_id)


DESCRIPTION = """Volume rendering over HTTP: upload 3D (and 4-D) volumes, query them, render
them by ray casting.

Conventions: lengths are world units (mm for medical data), the world frame is RAS (+x patient right, +y
anterior, +z superior), arrays are C-ordered (nz, ny, nx). Every error is JSON `{"detail": "<message>"}`
with the status each operation lists: 400 damaged file, 401 missing bearer token (only when the service has
one), 404 unknown volume id, 413 over a size limit, 415 unknown format, 422 a field out of range (the message
names it and the allowed range), 503 renderer busy or unavailable (with Retry-After when busy), 507 the
server's disk is full. docs/api.md in the repository is the full description.
"""


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or Settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        store = open_store(settings)
        if settings.demo_volume and store.status()["reachable"] and len(store) == 0:
            try:
                load_demo(store)
            except StoreUnavailable as exc:  # the service still starts; /readyz reports the store
                log.error("demo volume not stored: %s", exc.message)
        # the render service owns the GL thread; its renderer is built (every shader variant compiled) with
        # the context, and rebuilt with it after a GL fault
        renderer = RenderService(settings)
        try:
            renderer.start()
        except Exception as exc:  # /healthz reports it; the volume API keeps working
            log.error("renderer unavailable: %s", exc)
            if "ShaderError" in (renderer.error or ""):
                raise  # a shader bug fails the boot, not a user's request
        store.on_delete.append(renderer.release)
        app.state.settings, app.state.store, app.state.render = settings, store, renderer
        log.info("voxcast %s: %d volumes in %s; renderer %s", __version__, len(store), settings.data_dir,
                 renderer.info.get("gl_renderer", "unavailable"))
        yield
        store.close()
        renderer.stop()  # releases the renderer's GL objects, then the context

    # FastAPIOffline: /docs (Swagger UI 5) and /redoc load their scripts from the package, not a CDN, so they
    # work on a machine without internet access; the files are served at /static-offline-docs
    app = FastAPIOffline(title="voxcast", version=__version__, lifespan=lifespan, description=DESCRIPTION)
    install_handlers(app)
    openapi.install(app, token_required=bool(settings.token))  # voxcast's own 422 body; 401 with a token
    app.state.metrics = metrics.Metrics()
    app.include_router(health.router)
    # the API and /metrics ask for VOXCAST_TOKEN when it is set; /healthz, the page and /docs stay open
    protect(app, [metrics.router, volumes.router, render.router, pick.router], settings.token)
    web.mount(app)  # keep after the API routers: a mount at / shadows routes added after it

    # Outermost last: the access log sees every answer, 401s and 413s included.
    app.add_middleware(BodyLimit, limit=settings.max_upload_bytes)
    if settings.cors_origins:
        from fastapi.middleware.cors import CORSMiddleware

        app.add_middleware(CORSMiddleware, allow_origins=settings.cors_origins, allow_methods=["*"],
                           allow_headers=["*"], expose_headers=["Server-Timing", "X-Sample-Distance",
                                                          "X-Sample-Distance-Max", "ETag", "X-Render-Size",
                                                          "X-Render-Variant", "X-Error-Estimate",
                                                          "X-Pixel-Size", "X-Slice-Corner", "X-Slice-Axes",
                                                          "X-Orientation", "X-Voxcast-Replica"])
    app.add_middleware(AccessLog, observe=app.state.metrics.observe_request)
    # on every answer, errors included: which replica behind a balancer answered
    app.add_middleware(ReplicaHeader, name=settings.replica_name or socket.gethostname())
    return app


def cli(argv: list[str] | None = None) -> None:
    """`voxcast serve`. The measurement tools are separate commands (`voxcast-bench`, `voxcast-load`, the
    top-level `bench` package): the service never imports them."""
    parser = argparse.ArgumentParser(prog="voxcast", description="volume-rendering service")
    sub = parser.add_subparsers(dest="command", required=True)
    serve = sub.add_parser("serve", help="run the HTTP service")
    serve.add_argument("--host", default=None, help="default 127.0.0.1 (VOXCAST_HOST)")
    serve.add_argument("--port", type=int, default=None, help="default 8000 (VOXCAST_PORT)")
    serve.add_argument("--data", type=Path, default=None,
                       help="data directory, default ./data (VOXCAST_DATA_DIR)")
    serve.add_argument("--log-level", default="info")
    args = parser.parse_args(argv)

    import uvicorn

    overrides = {k: v for k, v in (("host", args.host), ("port", args.port), ("data_dir", args.data))
                 if v is not None}
    settings = Settings(**overrides)
    logging.basicConfig(level=args.log_level.upper(),
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    uvicorn.run(create_app(settings), host=settings.host, port=settings.port, log_level=args.log_level)


if __name__ == "__main__":
    cli()
