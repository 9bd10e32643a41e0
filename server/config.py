"""Service configuration: one Settings object, read from VOXCAST_* environment variables.

The object is created once (by the CLI or a test) and passed explicitly to `create_app`; nothing reads it
as a global.
"""

from __future__ import annotations

from pathlib import Path

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="VOXCAST_")

    host: str = "127.0.0.1"
    port: int = 8000
    data_dir: Path = Path("data")

    # Volumes
    max_volume_bytes: int = Field(1 << 30, description="largest stored volume (nx*ny*nz*itemsize), 413 above")
    max_upload_bytes: int = Field(2 << 30, description="largest request body, 413 above (checked while streaming)")
    demo_volume: bool = Field(True, description="load the embedded demo volume when the store is empty")

    # Rendering
    max_image_pixels: int = Field(4096 * 4096, description="width*height limit of one render")
    max_samples_per_ray: int = Field(20000, description="longest ray march allowed (422 above)")
    max_samples_per_frame: float = Field(4e9, description="pixels*rays*samples per ray, 422 above")
    gpu_budget_bytes: int = Field(2 << 30, description="GPU texture memory before LRU eviction")
    render_queue_size: int = Field(8, description="renders waiting for the GL thread; 503 when full")
    gl_device: str | None = Field(None, description="EGL device index to use; None picks the first")

    # Security / access
    token: str | None = Field(None, description="bearer token required by the API when set")
    cors_origins: list[str] = Field(default_factory=list, description="origins allowed by CORS")
