"""Schemathesis against the service's own OpenAPI document: no input the schema admits gives a 5xx, and
every answer is one the document lists for that operation, with its content type and body schema.

Runs against a real `voxcast serve` process (the lifespan, the GL thread and the middleware included),
seeded and bounded so that it takes well under two minutes on two cores.
"""

from __future__ import annotations

import httpx
import numpy as np
import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.checks import (
    content_type_conformance,
    not_a_server_error,
    response_schema_conformance,
    status_code_conformance,
)

from bench.service import Service
from server.config import Settings
from server.main import create_app
from tests.conftest import npy_bytes

CHECKS = [not_a_server_error, status_code_conformance, content_type_conformance, response_schema_conformance]


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    # renders are bounded to 256x256 here (a service may set lower limits) so the fuzzer
    # stays quick on llvmpipe
    env = {"VOXCAST_DEMO_VOLUME": "false", "VOXCAST_MAX_IMAGE_PIXELS": str(256 * 256)}
    svc = Service(tmp_path_factory.mktemp("fuzz") / "data", env=env).start()
    # one small real volume so that id-taking routes get exercised past the 404
    r = httpx.post(svc.url + "/volumes",
                   files={"file": ("seed.npy", npy_bytes(np.arange(64, dtype=np.uint8).reshape(4, 4, 4)))})
    svc.seed_id = r.json()["id"]
    yield svc
    svc.stop()


# The document is the app's own (static: building it needs no lifespan); the calls go to the real process.
schema = schemathesis.openapi.from_dict(create_app(Settings(demo_volume=False)).openapi())


@schema.parametrize()
@settings(max_examples=40, deadline=None, derandomize=True, database=None,
          suppress_health_check=list(HealthCheck))
def test_no_server_errors(case, service):
    if "volume_id" in (case.path_parameters or {}) and case.path_parameters["volume_id"].startswith("a"):
        case.path_parameters["volume_id"] = service.seed_id  # half the cases reach a real volume
    case.call_and_validate(base_url=service.url, checks=CHECKS, timeout=60)
    assert httpx.get(service.url + "/healthz").json()["status"] == "ok"
