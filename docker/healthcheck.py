#!/usr/bin/env python3
"""Container health check: GET http://127.0.0.1:$VOXCAST_PORT/healthz; exit 0 only when it says "ok".

Docker's HEALTHCHECK (and compose's) runs this inside the container. Exit codes follow Docker's meaning:
0 healthy, 1 unhealthy (a degraded renderer, an HTTP error, no answer, or an answer that is not the
service's JSON). The one line printed lands in `docker inspect`'s health log, so it names the renderer when
healthy and the reason when not. Standard library only: it must work in any image that has a Python.
"""

from __future__ import annotations

import json
import os
import sys
import urllib.error
import urllib.request

TIMEOUT_S = 4.0  # below compose's 5 s healthcheck timeout, so the reason is printed rather than cut off


def check(port: str, timeout: float = TIMEOUT_S) -> tuple[bool, str]:
    """(healthy, one-line reason) for the service on 127.0.0.1:port."""
    if not port.isdigit() or not 1 <= int(port) <= 65535:
        return False, f"VOXCAST_PORT={port!r} is not a port number (1-65535)"
    url = f"http://127.0.0.1:{int(port)}/healthz"
    # No proxies: an HTTP(S)_PROXY set for the service's own traffic must not reroute the loopback check.
    opener = urllib.request.build_opener(urllib.request.ProxyHandler({}))
    try:
        with opener.open(url, timeout=timeout) as resp:
            code, body = resp.status, resp.read()
    except urllib.error.HTTPError as exc:  # 503 is how /healthz says "degraded"
        code, body = exc.code, exc.read()
    except (urllib.error.URLError, OSError) as exc:
        reason = getattr(exc, "reason", exc)
        return False, f"no answer from {url}: {reason}"
    try:
        doc = json.loads(body)
    except ValueError:
        return False, f"{url} answered HTTP {code} with a body that is not JSON"
    if not isinstance(doc, dict):
        return False, f"{url} answered HTTP {code} with JSON that is not an object"
    status = doc.get("status")
    if code == 200 and status == "ok":
        return True, f"ok: {doc.get('gl_renderer', '?')} | {doc.get('gl_version', '?')}"
    detail = doc.get("detail")
    return False, f"HTTP {code}, status {status!r}" + (f": {detail}" if detail else "")


def main() -> int:
    healthy, line = check(os.environ.get("VOXCAST_PORT") or "8000")
    print(line if healthy else f"unhealthy: {line}")
    return 0 if healthy else 1


if __name__ == "__main__":
    sys.exit(main())
