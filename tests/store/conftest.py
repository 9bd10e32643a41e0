"""A real SeaweedFS (S3) per test module, and object stores or `voxcast serve` replicas over it."""

from __future__ import annotations

import secrets

import pytest

from tests.cluster.local import BUCKET, S3_ENV, SeaweedFS


@pytest.fixture(scope="module")
def seaweed(tmp_path_factory):
    store = SeaweedFS(tmp_path_factory.mktemp("seaweedfs")).start()
    yield store
    store.kill()


@pytest.fixture
def s3(seaweed, monkeypatch):
    """The running SeaweedFS (restarted if a test killed it), a fresh key prefix, AWS_* set for boto3."""
    if seaweed.proc is None or seaweed.proc.poll() is not None:
        seaweed.start()
    for k, v in S3_ENV.items():
        monkeypatch.setenv(k, v)
    seaweed.url = f"s3://{BUCKET}/{secrets.token_hex(4)}"
    return seaweed


@pytest.fixture
def object_store(s3, tmp_path):
    """make(name, **kw): an opened ObjectStore on the test's prefix with its own cache folder."""
    from server.volumes.object_store import ObjectStore

    made = []

    def make(name: str, cache_bytes: int = 1 << 30, ttl_s: float = 1.0) -> ObjectStore:
        store = ObjectStore(tmp_path / name, s3.url, s3.endpoint, cache_bytes, ttl_s)
        store.open()
        made.append(store)
        return store

    yield make
    for store in made:
        store.close()
