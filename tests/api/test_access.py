"""Access control, body limits, metrics and the access log."""

from __future__ import annotations

import asyncio
import json
import logging

import numpy as np
from fastapi.testclient import TestClient

from server.api import auth
from server.config import Settings
from server.main import create_app
from tests.conftest import npy_bytes, upload_array


def test_token_guards_the_api_but_not_health(tmp_path):
    s = Settings(data_dir=tmp_path, demo_volume=False, token="s3cret")
    with TestClient(create_app(s)) as c:
        assert c.get("/healthz").status_code == 200
        r = c.get("/volumes")
        assert r.status_code == 401 and "Bearer" in r.json()["detail"]
        assert r.headers["www-authenticate"] == "Bearer"
        assert c.get("/volumes", headers={"Authorization": "Bearer wrong"}).status_code == 401
        assert c.get("/metrics").status_code == 401
        ok = {"Authorization": "Bearer s3cret"}
        assert c.get("/volumes", headers=ok).json() == []
        r = c.post("/volumes", files={"file": ("v.npy", npy_bytes(np.zeros((2, 2, 2), np.uint8)))},
                   headers=ok)
        assert r.status_code == 201


def test_openapi_declares_the_bearer_scheme_on_every_guarded_route(tmp_path):
    def operations(spec):
        return {(m.upper(), path): op for path, ops in spec["paths"].items() for m, op in ops.items()}

    with TestClient(create_app(Settings(data_dir=tmp_path / "a", demo_volume=False, token="s3cret"))) as c:
        spec = c.get("/openapi.json").json()  # the document itself stays open
    assert spec["components"]["securitySchemes"]["HTTPBearer"] == {
        "type": "http", "scheme": "bearer", "description": auth.bearer.model.description}
    ops = operations(spec)
    assert ("GET", "/healthz") in ops and ("POST", "/volumes/{volume_id}/render") in ops
    probes = {("GET", "/healthz"), ("GET", "/readyz"), ("GET", "/livez")}  # orchestrators send no token
    assert probes <= set(ops)
    for key, op in ops.items():  # every route but the probes: a router added later must be guarded too
        assert op.get("security") == (None if key in probes else [{"HTTPBearer": []}]), key

    with TestClient(create_app(Settings(data_dir=tmp_path / "b", demo_volume=False))) as c:
        spec = c.get("/openapi.json").json()
    assert "securitySchemes" not in spec.get("components", {})  # no token: nothing asks for one
    assert all("security" not in op for op in operations(spec).values())


def test_a_body_without_the_token_is_refused_before_it_is_read(tmp_path):
    app = create_app(Settings(data_dir=tmp_path, demo_volume=False, token="s3cret"))
    sent = []

    async def receive():
        raise AssertionError("the body was read before the token was checked")

    async def send(message):
        sent.append(message)

    multipart = (b"content-type", b"multipart/form-data; boundary=b")
    for path, headers in (("/volumes", [(b"content-length", b"2000000000"), multipart]),
                          ("/volumes", [(b"transfer-encoding", b"chunked"), multipart,
                                        (b"authorization", b"Bearer wrong")]),
                          ("/volumes/0123456789abcdef/render", [(b"content-length", b"900000000"),
                                                                 (b"content-type", b"application/json")])):
        sent.clear()
        scope = {"type": "http", "method": "POST", "path": path, "raw_path": path.encode(),
                 "query_string": b"",
                 "root_path": "", "scheme": "http", "server": ("testserver", 80), "headers": headers}
        asyncio.run(app(scope, receive, send))
        start = sent[0]
        assert start["status"] == 401 and (b"www-authenticate", b"Bearer") in start["headers"]
        assert json.loads(sent[1]["body"]) == {"detail": auth.MESSAGE}
    with TestClient(app) as c:  # the same answer as the dependency's, whatever the body holds
        r = c.post("/volumes/0123456789abcdef/render", content=b"{not json")
        assert r.status_code == 401 and r.json() == {"detail": auth.MESSAGE}
        assert r.headers["www-authenticate"] == "Bearer"
        ok = c.post("/volumes/0123456789abcdef/render", content=b"{not json",
                    headers={"Authorization": "bearer s3cret"})  # the scheme's name is case-insensitive
        assert ok.status_code == 422


def test_body_over_limit_is_413_before_it_is_read(tmp_path):
    s = Settings(data_dir=tmp_path, demo_volume=False, max_upload_bytes=10_000)
    with TestClient(create_app(s)) as c:
        big = npy_bytes(np.zeros((30, 30, 30), np.uint8))
        r = c.post("/volumes", files={"file": ("v.npy", big)})
        assert r.status_code == 413 and "10000 bytes" in r.json()["detail"]

        def chunks():  # no Content-Length: the limit applies while streaming
            yield b'--b\r\nContent-Disposition: form-data; name="file"; filename="v.npy"\r\n\r\n'
            for _ in range(20):
                yield b"x" * 1000

        r = c.post("/volumes", content=chunks(), headers={"content-type": "multipart/form-data; boundary=b"})
        assert r.status_code == 413
        assert c.get("/volumes").json() == []


def test_cors_allow_list(tmp_path):
    s = Settings(data_dir=tmp_path, demo_volume=False, cors_origins=["https://viewer.example"])
    with TestClient(create_app(s)) as c:
        r = c.get("/volumes", headers={"Origin": "https://viewer.example"})
        assert r.headers["access-control-allow-origin"] == "https://viewer.example"
        # a page on another origin reads the render headers it shows (the error estimate among them)
        exposed = {h.strip().lower() for h in r.headers["access-control-expose-headers"].split(",")}
        assert {"server-timing", "x-render-size", "x-error-estimate"} <= exposed
        r = c.get("/volumes", headers={"Origin": "https://evil.example"})
        assert "access-control-allow-origin" not in r.headers


def test_metrics_count_requests_and_volumes(client):
    upload_array(client, np.zeros((4, 4, 4), np.uint8))
    client.get("/volumes")
    text = client.get("/metrics").text
    assert "voxcast_volumes_stored 1.0" in text
    assert "voxcast_volume_bytes_stored 64.0" in text
    assert 'voxcast_http_requests_total{method="GET",route="/volumes",status="200"} 1.0' in text
    assert 'voxcast_http_requests_total{method="POST",route="/volumes",status="201"} 1.0' in text


def test_one_structured_log_line_per_request(client, caplog):
    with caplog.at_level(logging.INFO, logger="voxcast.access"):
        client.get("/volumes/abc")
    (rec,) = [r for r in caplog.records if r.name == "voxcast.access"]
    import json

    line = json.loads(rec.getMessage())
    assert line["method"] == "GET" and line["path"] == "/volumes/abc" and line["status"] == 404
    assert line["route"] == "/volumes/{volume_id}" and line["ms"] >= 0


def test_errors_carry_no_internals(client):
    r = client.get("/volumes/../../etc/passwd")
    assert r.status_code == 404
    assert "Traceback" not in r.text and "/work" not in r.text
