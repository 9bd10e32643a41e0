"""Shared resources of a request, taken from the app's state (created once in the lifespan)."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Request

from server.config import Settings
from server.render.gl_thread import GLThread
from server.volumes.store import VolumeStore


def _store(request: Request) -> VolumeStore:
    return request.app.state.store


def _settings(request: Request) -> Settings:
    return request.app.state.settings


def _gl(request: Request) -> GLThread:
    return request.app.state.gl


StoreDep = Annotated[VolumeStore, Depends(_store)]
SettingsDep = Annotated[Settings, Depends(_settings)]
GLDep = Annotated[GLThread, Depends(_gl)]
