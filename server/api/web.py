"""The web client: serves the static page in the repository's web/ folder at `/`.

The client is plain ES modules with no build step (web/README.md), talking only to the public HTTP API.
Mounted LAST in `create_app`: a mount at `/` matches every path, so routes added after it would be shadowed.
"""

from __future__ import annotations

import logging
from pathlib import Path

from fastapi import FastAPI
from fastapi.staticfiles import StaticFiles

log = logging.getLogger("voxcast")

WEB_DIR = Path(__file__).parents[2] / "web"


def mount(app: FastAPI, web_dir: Path = WEB_DIR) -> None:
    """Serve `web_dir` at `/` (index.html for `/`); skipped with a warning when the folder is absent
    (a non-editable install carries only the Python package)."""
    if not (web_dir / "index.html").is_file():
        log.warning("web client not found at %s; serving the API only", web_dir)
        return
    app.mount("/", StaticFiles(directory=web_dir, html=True), name="web")
