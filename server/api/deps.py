"""Shared resources of a request, taken from the app's state (created once in the lifespan)."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Request

from server.config import Settings
from server.render.service import RenderService
from server.volumes.store import VolumeStore


def _store(request: Request) -> VolumeStore:
    return request.app.state.store


def _settings(request: Request) -> Settings:
    return request.app.state.settings


def _render(request: Request) -> RenderService:
    return request.app.state.render


StoreDep = Annotated[VolumeStore, Depends(_store)]
SettingsDep = Annotated[Settings, Depends(_settings)]
RenderDep = Annotated[RenderService, Depends(_render)]
