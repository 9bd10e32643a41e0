"""The OpenAPI document and its browsable pages: offline (no CDN), every field described,
every error listed."""

from __future__ import annotations

import re

import numpy as np
import pytest
from fastapi.testclient import TestClient

from server.main import create_app
from tests.conftest import upload_array

# The statuses each operation can answer besides its success, as the service raises them.
# The statuses each operation can answer besides its success, as the service raises them (401 only when the
# service has a token; 503 on every /volumes operation: the store may be a remote object store).
ERRORS = {
    ("post", "/volumes"): {400, 401, 413, 415, 422, 503, 507},
    ("get", "/volumes"): {401, 503},
    ("get", "/volumes/{volume_id}"): {401, 404, 503},
    ("delete", "/volumes/{volume_id}"): {401, 404, 503},
    ("get", "/volumes/{volume_id}/histogram"): {401, 404, 422, 503},
    ("post", "/volumes/{volume_id}/probe"): {401, 404, 413, 422, 503},
    ("get", "/volumes/{volume_id}/slice"): {401, 404, 422, 503},
    ("get", "/volumes/{volume_id}/reslice"): {401, 404, 422, 503},
    ("post", "/volumes/{volume_id}/render"): {401, 404, 413, 422, 503},
    ("post", "/volumes/{volume_id}/pick"): {401, 404, 413, 422, 503},
    ("get", "/metrics"): {401},
    ("get", "/healthz"): {503},
    ("get", "/readyz"): {503},
    ("get", "/livez"): set(),
}
HEALTH = ("/healthz", "/readyz", "/livez")


@pytest.fixture
def doc(client) -> dict:
    return client.get("/openapi.json").json()


@pytest.mark.parametrize("page", ["/docs", "/redoc"])
def test_docs_pages_load_everything_from_the_service(client, page):
    html = client.get(page).text
    assets = re.findall(r'(?:src|href)="([^"]+)"', html)
    assert any(a.endswith(".js") for a in assets), html
    for url in assets:
        assert not url.startswith(("http:", "https:", "//")), url  # no CDN: works offline
        r = client.get(url)
        assert r.status_code == 200, url
        if url.endswith(".js"):
            assert len(r.content) > 100_000 and "javascript" in r.headers["content-type"]
    assert "/openapi.json" in html


def test_swagger_ui_reads_openapi_3_1(client, doc):
    """The document is OpenAPI 3.1; Swagger UI renders 3.1 from version 5 on."""
    assert doc["openapi"].startswith("3.1")
    html = client.get("/docs").text
    js = next(u for u in re.findall(r'src="([^"]+)"', html) if "swagger-ui-bundle" in u)
    versions = set(re.findall(r'"(5\.\d+\.\d+)"', client.get(js).text))
    assert versions, "the bundled Swagger UI is not version 5"


@pytest.mark.parametrize("token", [None, "s3cret"])
def test_every_operation_lists_its_errors_with_the_real_body(settings, token):
    with TestClient(create_app(settings.model_copy(update={"token": token}))) as client:
        doc = client.get("/openapi.json").json()
    seen = set()
    for path, ops in doc["paths"].items():
        for method, op in ops.items():
            seen.add((method, path))
            want = ERRORS.get((method, path))
            assert want is not None, f"{method} {path}: add it to ERRORS"
            if token is None:
                want = want - {401}
            listed = {int(c) for c in op["responses"] if c.isdigit() and int(c) >= 400}
            assert listed == want, (method, path, listed)
            for code in set() if path in HEALTH else want:
                body = op["responses"][str(code)]["content"]["application/json"]["schema"]
                assert body == {"$ref": "#/components/schemas/ErrorBody"}, (method, path, code)
                assert op["responses"][str(code)]["description"], (method, path, code)
    assert seen == set(ERRORS)
    assert "HTTPValidationError" not in doc["components"]["schemas"]  # FastAPI's list-shaped 422 body
    assert doc["components"]["schemas"]["ErrorBody"]["required"] == ["detail"]


def _undescribed(schema: dict, where: str, schemas: dict, out: list[str]) -> None:
    for name, prop in (schema.get("properties") or {}).items():
        if not prop.get("description") and "$ref" not in prop:
            out.append(f"{where}.{name}")
        elif "$ref" in prop and not prop.get("description"):
            # a reference to a model: the model's own description serves
            ref = schemas[prop["$ref"].rsplit("/", 1)[-1]]
            if not ref.get("description"):
                out.append(f"{where}.{name}")


def test_every_field_and_parameter_is_described(doc):
    schemas = doc["components"]["schemas"]
    missing: list[str] = []
    for name, schema in schemas.items():
        _undescribed(schema, name, schemas, missing)
    for path, ops in doc["paths"].items():
        for method, op in ops.items():
            for p in op.get("parameters", []):
                if p["in"] == "query" and not (p.get("description") or p["schema"].get("description")):
                    missing.append(f"{method} {path} ?{p['name']}")
            assert op.get("summary"), (method, path)
    assert missing == []


def test_a_body_that_is_not_utf8_is_invalid_json_422(client):
    vid = upload_array(client, np.zeros((2, 2, 2), np.uint8)).json()["id"]
    r = client.post(f"/volumes/{vid}/probe", content=b"\xff\xfe$B\x11N",
                    headers={"content-type": "application/json"})
    assert r.status_code == 422 and "not valid JSON" in r.json()["detail"]
