"""The object store against a real SeaweedFS: shared volumes, deletes seen within the TTL, a bounded cache,
atomic uploads under kill -9, a store outage and its end. No GL: the store alone."""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap
import threading
import time

import numpy as np
import pytest

from server.errors import StoreUnavailable, VolumeNotFound
from server.main import load_demo
from server.volumes.model import Geometry

GEOM = Geometry(spacing=(0.5, 1.0, 2.0), origin=(1.0, 2.0, 3.0))


def test_a_volume_added_through_one_store_is_listed_and_read_through_another(object_store):
    a, b = object_store("a"), object_store("b")
    arr = np.random.default_rng(1).integers(-500, 500, (6, 7, 8), dtype=np.int16)
    added = a.add("ramp", arr, GEOM)
    assert b.infos() == [added.info()]  # listed at once, not after a TTL
    got = b.get(added.id)
    assert got.info() == added.info() and got.geometry == GEOM
    assert np.array_equal(got.data, arr) and got.data.dtype == arr.dtype
    assert b.status()["cached_volumes"] == 1 and (b.root / "volumes" / added.id / "data.npy").exists()


def test_a_delete_elsewhere_is_404_within_the_ttl_and_frees_the_cache_and_gpu(object_store):
    a, b = object_store("a"), object_store("b", ttl_s=1.0)
    freed: list[str] = []
    b.on_delete.append(freed.append)  # the renderer's texture release hangs here in the service
    vol = a.add("doomed", np.zeros((3, 3, 3), np.uint8), GEOM)
    b.get(vol.id)
    a.delete(vol.id)
    t0 = time.monotonic()
    while True:
        try:
            b.get(vol.id)
        except VolumeNotFound:
            break
        assert time.monotonic() - t0 < 1.0 + 0.5, "still served after the TTL"
        time.sleep(0.02)
    assert freed == [vol.id]
    assert not (b.root / "volumes" / vol.id).exists() and b.status()["cached_volumes"] == 0
    assert b.infos() == [] and not b.known(vol.id)
    with pytest.raises(VolumeNotFound):
        a.delete(vol.id)


def test_the_background_listing_frees_a_deleted_volume_nobody_asks_for(object_store):
    a, b = object_store("a"), object_store("b", ttl_s=0.3)
    freed: list[str] = []
    b.on_delete.append(freed.append)
    vol = a.add("doomed", np.zeros((3, 3, 3), np.uint8), GEOM)
    b.get(vol.id)
    a.delete(vol.id)
    deadline = time.monotonic() + 5
    while not freed and time.monotonic() < deadline:
        time.sleep(0.05)
    assert freed == [vol.id] and not (b.root / "volumes" / vol.id).exists()


def test_the_local_cache_stays_within_its_budget(object_store):
    a = object_store("a")
    b = object_store("b", cache_bytes=2500)  # room for two 1000-byte volumes, not three
    vols = [a.add(f"v{i}", np.full((10, 10, 10), i, np.uint8), GEOM) for i in range(3)]
    for v in vols:
        b.get(v.id)
    cached = {p.name for p in (b.root / "volumes").iterdir()}
    assert cached == {vols[1].id, vols[2].id} and b.status()["cache_bytes"] == 2000
    again = b.get(vols[0].id)  # evicted, fetched again (least recently used out: vols[1])
    assert np.array_equal(again.data, np.zeros((10, 10, 10), np.uint8))
    assert {p.name for p in (b.root / "volumes").iterdir()} == {vols[0].id, vols[2].id}
    assert len(b.infos()) == 3  # eviction is local: the store keeps all


def test_kill_9_after_the_data_before_the_commit_leaves_no_volume(object_store, s3, tmp_path):
    """A replica process killed between the upload of data.npy and meta.json (the worst moment)."""
    script = textwrap.dedent(f"""
        import os, signal, numpy as np
        from server.volumes.object_store import ObjectStore
        from server.volumes.model import Geometry
        store = ObjectStore({str(tmp_path / 'victim')!r}, {s3.url!r}, {s3.endpoint!r}, 1 << 30, 1.0)
        store.open()
        real = store.s3.upload_file
        def upload(path, bucket, key, **kw):
            if key.endswith("meta.json"):
                os.kill(os.getpid(), signal.SIGKILL)
            return real(path, bucket, key, **kw)
        store.s3.upload_file = upload
        store.add("half", np.ones((50, 50, 50), np.uint16), Geometry())
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    bucket, prefix = s3.url[5:].split("/", 1)
    keys = [o["Key"] for o in s3.client().list_objects_v2(Bucket=bucket, Prefix=prefix).get("Contents", [])]
    assert len(keys) == 1 and keys[0].endswith("/data.npy")  # the data got there; the commit did not
    b = object_store("b")
    assert b.infos() == []
    import server.volumes.object_store as mod

    mod.ORPHAN_AGE_S, old = -1, mod.ORPHAN_AGE_S  # the listing removes dead uploads past this age
    try:
        b.refresh()
    finally:
        mod.ORPHAN_AGE_S = old
    assert s3.client().list_objects_v2(Bucket=bucket, Prefix=prefix).get("Contents", []) == []


def test_store_outage_serves_fresh_copies_then_503_then_resumes_by_itself(object_store, s3):
    a = object_store("a", ttl_s=1.0)
    cached = a.add("cached", np.ones((3, 3, 3), np.uint8), GEOM)
    b = object_store("b", ttl_s=1.0)
    elsewhere = b.add("not cached by a", np.ones((4, 4, 4), np.uint8), GEOM)
    a.get(cached.id)
    s3.kill()
    t_down = time.monotonic()
    assert a.get(cached.id).id == cached.id  # confirmed less than a TTL ago: still served
    with pytest.raises(StoreUnavailable) as exc:
        a.get(elsewhere.id)
    assert exc.value.status == 503 and exc.value.retry_after_s >= 1
    with pytest.raises(StoreUnavailable):
        a.infos()
    with pytest.raises(StoreUnavailable):
        a.add("refused", np.ones((3, 3, 3), np.uint8), GEOM)
    assert list((a.root / "tmp").iterdir()) == []  # nothing half-staged left behind
    time.sleep(max(0.0, 1.1 - (time.monotonic() - t_down)))
    with pytest.raises(StoreUnavailable):
        a.get(cached.id)  # past its TTL, not confirmable
    assert a.status()["reachable"] is False and "detail" in a.status()
    s3.start()
    deadline = time.monotonic() + 10
    while not a.status()["reachable"]:  # the refresher notices without any request
        assert time.monotonic() < deadline
        time.sleep(0.1)
    while True:  # SeaweedFS may answer InternalError for a moment after its restart: 503s until then
        try:
            assert a.get(elsewhere.id).id == elsewhere.id
            break
        except StoreUnavailable:
            assert time.monotonic() < deadline
            time.sleep(0.2)
    assert {i["id"] for i in a.infos()} == {cached.id, elsewhere.id}


def test_concurrent_starts_store_the_demo_volume_once(object_store):
    stores = [object_store(f"r{i}") for i in range(3)]
    threads = [threading.Thread(target=load_demo, args=(s,)) for s in stores]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    listed = stores[0].infos()
    assert len(listed) == 1 and listed[0]["name"].startswith("demo") and listed[0]["dims"] == [181, 217, 181]
    assert all(s.infos() == listed for s in stores)


def test_ids_that_could_not_be_made_here_are_404_without_asking_the_store(object_store):
    a = object_store("a")
    for bad in ("../../etc", "ABCDEF0123456789", "0" * 15, "0" * 17, ""):
        with pytest.raises(VolumeNotFound):
            a.get(bad)
