"""The local volume store: every acknowledged volume survives a restart, nothing half-written is seen.

`open_store(settings)` picks the store: this one on the data directory (the default), or the object store
(server/volumes/object_store.py) when VOXCAST_STORE_URL names an s3:// bucket; then this directory layout is
its bounded local cache. Both answer the same calls: list / infos / get / known / add / delete / status.

Layout under the data directory:
    volumes/<id>/data.npy    the array as stored (C order, shape (nz, ny, nx); (frames, nz, ny, nx) for 4-D)
    volumes/<id>/meta.json   name, geometry, range, frames, frame interval, sha256 of data.npy
    tmp/                     uploads and volumes being written; emptied at start-up

A volume is written into tmp/<id>/ (each file fsynced), then renamed to volumes/<id>/ and the parent
directory fsynced: the rename is atomic, so after a crash a volume is either whole or absent. Ids are made
here (random hex, or derived from the content for the demo volume), never taken from a request, so no path is
ever built from user input.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import re
import secrets
import shutil
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from server.config import Settings
from server.errors import InsufficientStorage, VolumeNotFound
from server.volumes.model import Geometry, Volume

log = logging.getLogger("voxcast.store")
ID_RE = re.compile(r"^[0-9a-f]{16}$")


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _raise_if_full(exc: OSError) -> None:
    if exc.errno in (28, 122):  # ENOSPC, EDQUOT
        raise InsufficientStorage(
            "the server's disk is full; the volume was not stored (free space or delete volumes)"
        ) from None


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


class VolumeStore:
    def __init__(self, root: Path):
        self.root = Path(root)
        self.volumes_dir = self.root / "volumes"
        self.tmp_dir = self.root / "tmp"
        self._volumes: dict[str, Volume] = {}
        self._lock = threading.Lock()
        self.on_delete: list[Callable[[str], None]] = []  # e.g. the renderer releasing textures

    # -- start-up -----------------------------------------------------------------------------------
    def open(self) -> None:
        self.volumes_dir.mkdir(parents=True, exist_ok=True)
        if self.tmp_dir.exists():
            shutil.rmtree(self.tmp_dir, ignore_errors=True)  # half-written uploads of a crashed run
        self.tmp_dir.mkdir(parents=True, exist_ok=True)
        loaded = []
        for d in self.volumes_dir.iterdir():
            if not (d.is_dir() and ID_RE.match(d.name)):
                continue
            try:
                loaded.append(self._load(d))
            except Exception as exc:  # a damaged entry must not stop the service
                log.error("skipping damaged volume %s: %s", d.name, exc)
        for _, volume in sorted(loaded, key=lambda cv: cv[0]):  # GET /volumes lists in upload order
            self._volumes[volume.id] = volume

    def _load(self, d: Path) -> tuple[float, Volume]:
        """(creation time, volume) of a stored entry; entries from before `created` was kept use mtime."""
        meta = json.loads((d / "meta.json").read_text())
        created = float(meta.get("created", (d / "meta.json").stat().st_mtime))
        data_path = d / "data.npy"
        if meta.get("sha256") and _sha256(data_path) != meta["sha256"]:
            raise ValueError("data.npy does not match the checksum in meta.json")
        data = np.load(data_path, mmap_mode="r", allow_pickle=False)
        return created, self._volume(d.name, meta, data)

    @staticmethod
    def _volume(volume_id: str, meta: dict, data: np.ndarray) -> Volume:
        """The Volume a stored entry's metadata and (memory-mapped) data make."""
        geom = Geometry(
            spacing=tuple(meta["spacing"]),
            origin=tuple(meta["origin"]),
            direction=tuple(tuple(r) for r in meta["direction"]),
        )
        return Volume(volume_id, meta["name"], data, geom, tuple(meta["range"]), meta.get("sha256", ""),
                      bool(meta.get("is_labels", False)), meta.get("segments"),
                      frame_interval_s=meta.get("frame_interval_s"))

    # -- queries ------------------------------------------------------------------------------------
    def list(self) -> list[Volume]:
        with self._lock:
            return list(self._volumes.values())

    def get(self, volume_id: str) -> Volume:
        with self._lock:
            v = self._volumes.get(volume_id)
        if v is None:
            raise VolumeNotFound(volume_id)
        return v

    def infos(self, fresh: bool = True) -> list[dict]:
        """Every stored volume's metadata (GET /volumes), in upload order; `fresh=False`: what is known now,
        without asking a remote store (metrics)."""
        return [v.info() for v in self.list()]

    def known(self, volume_id: str) -> bool:
        """Whether the volume is held here now (no I/O: safe on the event loop)."""
        with self._lock:
            return volume_id in self._volumes

    def status(self) -> dict:
        """For /healthz and /readyz: which store, and whether it can be reached."""
        return {"backend": "local", "reachable": True}

    def close(self) -> None:
        """Nothing to stop for the local store (the object store stops its refresher)."""

    def __len__(self) -> int:
        return len(self._volumes)

    def new_tmp_path(self, suffix: str = "") -> Path:
        """A fresh path under tmp/ for an upload being received (removed at the next start if left)."""
        return self.tmp_dir / f"upload-{secrets.token_hex(8)}{suffix}"

    # -- changes ------------------------------------------------------------------------------------
    def add(self, name: str, data: np.ndarray, geometry: Geometry, is_labels: bool = False,
            segments: list[dict] | None = None, frame_interval_s: float | None = None,
            volume_id: str | None = None) -> Volume:
        """Store a volume: `data` is (nz, ny, nx), or (frames, nz, ny, nx) for a 4-D series. `volume_id` only
        for content-derived ids (the demo), where an equal volume may be stored already."""
        work, meta = self._stage(name, data, geometry, is_labels, segments, frame_interval_s, volume_id)
        return self._commit(work, meta)

    def _stage(self, name: str, data: np.ndarray, geometry: Geometry, is_labels: bool,
               segments: list[dict] | None, frame_interval_s: float | None,
               volume_id: str | None) -> tuple[Path, dict]:
        """Write data.npy and meta.json (each fsynced) into tmp/<id>/; (that folder, the metadata)."""
        volume_id = volume_id or secrets.token_hex(8)
        work = self.tmp_dir / volume_id
        try:
            work.mkdir(parents=True)
            data_path = work / "data.npy"
            with open(data_path, "wb") as f:
                np.save(f, data, allow_pickle=False)
                f.flush()
                os.fsync(f.fileno())
            rng = (float(data.min()), float(data.max()))
            meta = {
                "name": name,
                "dims": [int(data.shape[-1]), int(data.shape[-2]), int(data.shape[-3])],
                "frames": int(data.shape[0]) if data.ndim == 4 else 1,
                "frame_interval_s": frame_interval_s,
                "dtype": data.dtype.name,
                "spacing": list(geometry.spacing),
                "origin": list(geometry.origin),
                "direction": [list(r) for r in geometry.direction],
                "range": list(rng),
                "sha256": _sha256(data_path),
                "created": time.time(),
                "is_labels": is_labels,
                "segments": segments,
            }
            with open(work / "meta.json", "w") as f:
                json.dump(meta, f)
                f.flush()
                os.fsync(f.fileno())
            _fsync_dir(work)
        except OSError as exc:
            shutil.rmtree(work, ignore_errors=True)
            _raise_if_full(exc)
            raise
        return work, meta

    def _commit(self, work: Path, meta: dict) -> Volume:
        """Rename a staged tmp/<id>/ into volumes/<id>/ (atomic) and make it visible."""
        volume_id = work.name
        final = self.volumes_dir / volume_id
        try:
            if final.exists():  # a content-derived id stored before: the same bytes
                shutil.rmtree(work, ignore_errors=True)
            else:
                os.rename(work, final)
                _fsync_dir(self.volumes_dir)
        except OSError as exc:
            shutil.rmtree(work, ignore_errors=True)
            _raise_if_full(exc)
            raise
        vol = self._volume(volume_id, meta, np.load(final / "data.npy", mmap_mode="r"))
        with self._lock:
            self._volumes[volume_id] = vol
        return vol

    def delete(self, volume_id: str) -> None:
        with self._lock:
            if volume_id not in self._volumes:
                raise VolumeNotFound(volume_id)
            del self._volumes[volume_id]
        for cb in self.on_delete:
            cb(volume_id)
        # rename first so a crash mid-delete never leaves a half volume in volumes/
        trash = self.tmp_dir / f"deleted-{volume_id}"
        os.rename(self.volumes_dir / volume_id, trash)
        shutil.rmtree(trash, ignore_errors=True)


def open_store(settings: Settings) -> VolumeStore:
    """The store the settings name, opened: the object store for an s3:// VOXCAST_STORE_URL, else local."""
    if settings.store_url:
        from server.volumes.object_store import ObjectStore  # boto3 is imported only when it is used

        store: VolumeStore = ObjectStore(settings.data_dir, settings.store_url, settings.s3_endpoint_url,
                                         settings.cache_bytes, settings.cache_ttl_s)
    else:
        store = VolumeStore(settings.data_dir)
    store.open()
    return store
