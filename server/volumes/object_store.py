"""The object store: volumes in an S3-compatible bucket, the data directory a bounded local cache.

Selected by VOXCAST_STORE_URL=s3://BUCKET/PREFIX (server/volumes/store.py `open_store`), so that any number of
replicas serve the same volumes: an upload through one is listed, probed and rendered by every other.

Layout in the bucket, per volume (ids as in the local store):
    PREFIX/volumes/<id>/data.npy     the array, as in the local store
    PREFIX/volumes/<id>/meta.json    the local store's metadata plus `info` (what GET /volumes lists)

meta.json is written last and deleted first: it is the commit mark. One PUT is atomic in S3 (a multipart
upload that never completes is never an object), so a replica killed mid-upload leaves at most a data.npy
without its meta.json, which nobody lists, and which the next listing removes once it is an hour old.

Every replica keeps what it fetched in the local cache (the local store's layout under the data directory),
evicted least recently used first past VOXCAST_CACHE_BYTES. GET /volumes lists the bucket each time
(one LIST, plus one GET per meta.json not seen before: metadata never changes). A cached volume is
revalidated against the bucket at most once per VOXCAST_CACHE_TTL_S (a HEAD of its meta.json, or the
listing a background thread makes every TTL): a volume deleted through another replica answers 404 here
within one TTL, and its cache entry and GPU texture are freed (the on_delete callbacks) when the listing
misses it. While the bucket cannot be reached, a copy confirmed within the TTL is still served; anything
else is StoreUnavailable (503 + Retry-After), and the refresher keeps trying, so service resumes by itself
when the store returns.
"""

from __future__ import annotations

import logging
import shutil
import threading
import time
from collections import OrderedDict
from pathlib import Path

import boto3
import numpy as np
from botocore.config import Config
from botocore.exceptions import BotoCoreError, ClientError

from server.errors import StoreUnavailable, VolumeNotFound
from server.volumes.model import Geometry, Volume
from server.volumes.store import ID_RE, VolumeStore, _sha256

log = logging.getLogger("voxcast.store")

ORPHAN_AGE_S = 3600  # a data.npy without meta.json older than this is a dead upload, not one in progress
# Short timeouts and one retry: a store that is down must turn into a prompt 503, not a hung request.
CLIENT_CONFIG = Config(connect_timeout=2, read_timeout=30, retries={"max_attempts": 2, "mode": "standard"},
                       s3={"addressing_style": "path"})  # path style: works on every S3-compatible server


def parse_store_url(url: str) -> tuple[str, str]:
    """(bucket, key prefix ending in '/' or empty) of s3://BUCKET/PREFIX."""
    rest = url.removeprefix("s3://")
    bucket, _, prefix = rest.partition("/")
    prefix = prefix.strip("/")
    return bucket, (prefix + "/" if prefix else "")


def _missing(exc: ClientError) -> bool:
    return exc.response.get("Error", {}).get("Code") in ("404", "NoSuchKey", "NotFound")


class ObjectStore(VolumeStore):
    def __init__(self, root: Path, url: str, endpoint_url: str | None, cache_bytes: int, ttl_s: float,
                 client=None):
        super().__init__(root)
        self.url = url
        self.bucket, self.prefix = parse_store_url(url)
        self.cache_bytes, self.ttl_s = cache_bytes, ttl_s
        self.s3 = client or boto3.client("s3", endpoint_url=endpoint_url, config=CLIENT_CONFIG)
        self._catalogue: dict[str, dict] = {}  # id -> meta.json of every volume in the bucket (immutable)
        self._checked: dict[str, float] = {}  # id -> monotonic time the bucket last confirmed it
        self._lru: OrderedDict[str, int] = OrderedDict()  # cached ids -> bytes, least recently used first
        self._fetching: dict[str, threading.Lock] = {}
        self._error: str | None = "not contacted yet"
        self._stop = threading.Event()
        self._refresher: threading.Thread | None = None

    # -- start / stop -------------------------------------------------------------------------------
    def open(self) -> None:
        super().open()  # what an earlier run cached: kept, revalidated before it is served
        for volume in self.list():
            self._lru[volume.id] = volume.nbytes
        try:
            self.refresh()
        except StoreUnavailable as exc:  # readiness says so; the refresher keeps trying
            log.error("object store %s unreachable at start: %s", self.url, exc.message)
        self._refresher = threading.Thread(target=self._refresh_loop, name="store-refresh", daemon=True)
        self._refresher.start()

    def close(self) -> None:
        self._stop.set()
        if self._refresher is not None:
            self._refresher.join(timeout=5)

    def _refresh_loop(self) -> None:
        while not self._stop.wait(self.ttl_s):
            try:
                self.refresh()
            except StoreUnavailable:
                pass  # recorded in status(); tried again next period
            except Exception:  # never let the refresher die: it is how service resumes
                log.exception("store refresh failed")

    # -- talking to the bucket ----------------------------------------------------------------------
    def _key(self, volume_id: str, name: str) -> str:
        return f"{self.prefix}volumes/{volume_id}/{name}"

    def _call(self, what: str, fn, *args, **kwargs):
        """One S3 call; connection faults and server errors become StoreUnavailable, and are recorded."""
        try:
            out = fn(*args, **kwargs)
        except ClientError as exc:
            if _missing(exc):
                raise
            self._failed(f"{what}: {exc.response.get('Error', {}).get('Code')} {exc}")
        except (BotoCoreError, OSError) as exc:
            self._failed(f"{what}: {exc}")
        self._error = None
        return out

    def _failed(self, detail: str):
        self._error = detail
        raise StoreUnavailable(f"the volume store ({self.url}) cannot be reached; try again shortly "
                               f"({detail})")

    def refresh(self) -> None:
        """List the bucket once: learn new volumes, forget deleted ones (freeing cache and GPU texture)."""
        started = time.monotonic()
        listed: dict[str, bool] = {}  # id -> has meta.json
        data_age: dict[str, float] = {}
        pages = self.s3.get_paginator("list_objects_v2").paginate(Bucket=self.bucket,
                                                                  Prefix=f"{self.prefix}volumes/")
        for page in self._call("list", list, pages):
            for obj in page.get("Contents", []):
                parts = obj["Key"][len(self.prefix):].split("/")
                if len(parts) != 3 or not ID_RE.match(parts[1]):
                    continue
                listed.setdefault(parts[1], False)
                if parts[2] == "meta.json":
                    listed[parts[1]] = True
                elif parts[2] == "data.npy":
                    data_age[parts[1]] = time.time() - obj["LastModified"].timestamp()
        for volume_id, committed in listed.items():
            if committed and volume_id not in self._catalogue:
                try:
                    self._catalogue[volume_id] = self._read_meta(volume_id)
                except VolumeNotFound:  # deleted between the listing and now
                    continue
            elif not committed and data_age.get(volume_id, 0) > ORPHAN_AGE_S:
                log.warning("removing %s: an upload that never committed", volume_id)
                self._call("delete", self.s3.delete_object, Bucket=self.bucket,
                           Key=self._key(volume_id, "data.npy"))
        with self._lock:
            gone = [v for v in set(self._catalogue) | set(self._volumes)
                    if not listed.get(v) and self._checked.get(v, float("-inf")) < started]
            for volume_id, committed in listed.items():
                if committed:
                    self._checked[volume_id] = max(self._checked.get(volume_id, started), started)
        for volume_id in gone:
            self._forget(volume_id)

    def _read_meta(self, volume_id: str) -> dict:
        import json

        try:
            obj = self._call("get meta", self.s3.get_object, Bucket=self.bucket,
                             Key=self._key(volume_id, "meta.json"))
            return json.loads(self._call("read meta", obj["Body"].read))
        except ClientError:
            raise VolumeNotFound(volume_id) from None

    def _confirm(self, volume_id: str) -> None:
        """Ask the bucket whether the volume still exists (VolumeNotFound if not, after forgetting it)."""
        t = time.monotonic()
        try:
            self._call("head", self.s3.head_object, Bucket=self.bucket, Key=self._key(volume_id, "meta.json"))
        except ClientError:
            self._forget(volume_id)
            raise VolumeNotFound(volume_id) from None
        with self._lock:
            self._checked[volume_id] = t

    # -- queries ------------------------------------------------------------------------------------
    def infos(self, fresh: bool = True) -> list[dict]:
        if fresh:  # one LIST: an upload through another replica is listed at once (503 while it is down)
            self.refresh()
        with self._lock:
            metas = sorted(self._catalogue.items(), key=lambda kv: kv[1].get("created", 0.0))
        return [meta["info"] for _, meta in metas]

    def __len__(self) -> int:
        return len(self._catalogue)

    def get(self, volume_id: str) -> Volume:
        if not ID_RE.match(volume_id):
            raise VolumeNotFound(volume_id)
        with self._lock:
            fresh = time.monotonic() - self._checked.get(volume_id, float("-inf")) < self.ttl_s
            volume = self._volumes.get(volume_id)
        if not fresh:
            self._confirm(volume_id)
        if volume is None:
            volume = self._fetch(volume_id)
        with self._lock:
            if volume_id in self._lru:
                self._lru.move_to_end(volume_id)
        return volume

    def _fetch(self, volume_id: str) -> Volume:
        """Download a volume into the cache (one download per volume however many requests wait for it)."""
        with self._lock:
            lock = self._fetching.setdefault(volume_id, threading.Lock())
        with lock:
            with self._lock:
                if volume_id in self._volumes:
                    return self._volumes[volume_id]
            meta = self._catalogue.get(volume_id) or self._read_meta(volume_id)
            work = self.tmp_dir / f"fetch-{volume_id}"
            shutil.rmtree(work, ignore_errors=True)
            work.mkdir(parents=True)
            try:
                self._call_missing_is_404(volume_id, self.s3.download_file, self.bucket,
                                          self._key(volume_id, "data.npy"), str(work / "data.npy"))
                if meta.get("sha256") and _sha256(work / "data.npy") != meta["sha256"]:
                    self._failed(f"volume {volume_id}'s data does not match its checksum (changed mid-read?)")
                self._write_meta(work, meta)
                final = self.volumes_dir / volume_id
                shutil.rmtree(final, ignore_errors=True)
                work.rename(final)
            finally:
                shutil.rmtree(work, ignore_errors=True)
            volume = self._volume(volume_id, meta, np.load(final / "data.npy", mmap_mode="r"))
            with self._lock:
                self._catalogue[volume_id] = meta
                self._volumes[volume_id] = volume
                self._lru[volume_id] = volume.nbytes
            self._evict(keep=volume_id)
            with self._lock:
                self._fetching.pop(volume_id, None)
            return volume

    def _call_missing_is_404(self, volume_id: str, fn, *args) -> None:
        try:
            self._call("download", fn, *args)
        except ClientError:
            raise VolumeNotFound(volume_id) from None

    @staticmethod
    def _write_meta(folder: Path, meta: dict) -> None:
        import json

        (folder / "meta.json").write_text(json.dumps(meta))

    def _evict(self, keep: str) -> None:
        """Drop least recently used cache entries past the budget (GPU textures stay: they have their own)."""
        while True:
            with self._lock:
                if sum(self._lru.values()) <= self.cache_bytes or len(self._lru) <= 1:
                    return
                victim = next(v for v in self._lru if v != keep)
                del self._lru[victim]
                self._volumes.pop(victim, None)
            shutil.rmtree(self.volumes_dir / victim, ignore_errors=True)  # open mmaps stay valid (Linux)

    # -- changes ------------------------------------------------------------------------------------
    def add(self, name: str, data: np.ndarray, geometry: Geometry, is_labels: bool = False,
            segments: list[dict] | None = None, frame_interval_s: float | None = None,
            volume_id: str | None = None) -> Volume:
        work, meta = self._stage(name, data, geometry, is_labels, segments, frame_interval_s, volume_id)
        volume_id = work.name
        try:
            staged = self._volume(volume_id, meta, np.load(work / "data.npy", mmap_mode="r"))
            meta["info"] = staged.info()
            self._write_meta(work, meta)
            # data first, meta.json last: the volume exists for others only once both are whole
            self._call("upload", self.s3.upload_file, str(work / "data.npy"), self.bucket,
                       self._key(volume_id, "data.npy"))
            self._call("upload", self.s3.upload_file, str(work / "meta.json"), self.bucket,
                       self._key(volume_id, "meta.json"), ExtraArgs={"ContentType": "application/json"})
        except BaseException:
            shutil.rmtree(work, ignore_errors=True)
            raise
        with self._lock:  # confirmed before it is visible here, so a listing made before it keeps it
            self._checked[volume_id] = time.monotonic()
            self._catalogue[volume_id] = meta
        volume = self._commit(work, meta)
        with self._lock:
            self._lru[volume_id] = volume.nbytes
        self._evict(keep=volume_id)
        return volume

    def delete(self, volume_id: str) -> None:
        if not ID_RE.match(volume_id):
            raise VolumeNotFound(volume_id)
        self._confirm(volume_id)  # 404 when it is not in the bucket
        self._call("delete", self.s3.delete_object, Bucket=self.bucket, Key=self._key(volume_id, "meta.json"))
        self._call("delete", self.s3.delete_object, Bucket=self.bucket, Key=self._key(volume_id, "data.npy"))
        self._forget(volume_id)

    def _forget(self, volume_id: str) -> None:
        """A volume gone from the bucket: out of the catalogue, the cache and (through on_delete) the GPU."""
        with self._lock:
            known = self._catalogue.pop(volume_id, None) is not None
            self._checked.pop(volume_id, None)
            self._lru.pop(volume_id, None)
            known = (self._volumes.pop(volume_id, None) is not None) or known
        if known:  # its texture may be on the GPU even when the disk cache let it go
            for cb in self.on_delete:
                cb(volume_id)
        shutil.rmtree(self.volumes_dir / volume_id, ignore_errors=True)

    def status(self) -> dict:
        with self._lock:
            used, n = sum(self._lru.values()), len(self._lru)
        out = {"backend": "s3", "url": self.url, "reachable": self._error is None,
               "cached_volumes": n, "cache_bytes": used, "cache_limit_bytes": self.cache_bytes}
        if self._error is not None:
            out["detail"] = self._error
        return out
