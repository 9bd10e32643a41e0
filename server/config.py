"""Service configuration: one Settings object, read from VOXCAST_* environment variables.

The object is created once (by the CLI or a test) and passed explicitly to `create_app`; nothing reads it
as a global.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="VOXCAST_")

    host: str = "127.0.0.1"
    port: int = 8000
    data_dir: Path = Path("data")

    # Volumes
    max_volume_bytes: int = Field(1 << 30, description="largest stored volume (nx*ny*nz*itemsize), 413 above")
    max_upload_bytes: int = Field(2 << 30,
                                  description="largest request body, 413 above (checked while streaming)")
    demo_volume: bool = Field(True, description="load the embedded demo volume when the store is empty")

    # Rendering
    max_image_pixels: int = Field(4096 * 4096, description="width*height limit of one render")
    max_samples_per_ray: int = Field(20000, description="longest ray march allowed (422 above)")
    max_samples_per_frame: float = Field(4e9, description="pixels*rays*samples per ray, 422 above")
    # Shadow samples (issue 19) have their own limit: counted as a worst case (a shadow ray from every shaded
    # sample, each as long as the cap allows, no early stop or skipping), the README's 384x384 shadowed demo
    # head counts 1.7e10 and took 22 s on llvmpipe at a load of ~9; 4e10 lets the page's shadowed stills
    # (up to 640 px) through and refuses what would hold the GL thread for minutes (docs/performance.md).
    max_shadow_samples_per_frame: float = Field(4e10, description="pixels*rays*shadow rays per ray*samples "
                                                "per shadow ray, 422 above")
    gpu_budget_bytes: int = Field(2 << 30, description="GPU texture memory before LRU eviction")
    render_queue_size: int = Field(8, description="renders waiting for the GL thread; 503 when full")
    gl_device: str | None = Field(None, description="EGL device index to use; None picks the first")
    # How the ray march runs, per host (docs/architecture.md, "Two entry points"): one fragment per pixel
    # through the raster pipeline, or one GL 4.3 compute invocation per pixel writing an image (for GPUs
    # whose raster hardware is limited, such as datacentre cards). Same frames within 1e-6.
    march: Literal["fragment", "compute"] = Field("fragment", description="fragment or compute: the ray "
                                                  "march's shader stage (VOXCAST_MARCH)")

    # Where volumes live (README, "Deploy"). Unset: the data directory is the store. s3://BUCKET/PREFIX: an
    # S3-compatible object store holds them (credentials from the standard AWS_* variables) and the data
    # directory is a bounded cache, so any number of replicas serve the same volumes.
    store_url: str | None = Field(None, pattern=r"^s3://[a-z0-9][a-z0-9.-]{1,61}[a-z0-9](/.*)?$",
                                  description="s3://BUCKET/PREFIX of the shared store; unset = data_dir")
    s3_endpoint_url: str | None = Field(None, description="S3 endpoint (MinIO, SeaweedFS, Ceph); unset = AWS")
    cache_bytes: int = Field(20 << 30, ge=1, description="object store only: local cache before LRU eviction")
    cache_ttl_s: float = Field(1.0, gt=0, le=3600,
                               description="object store only: revalidate a cached volume at most this often")
    replica_name: str | None = Field(None, description="X-Voxcast-Replica response header; unset = host name")

    # Security / access
    token: str | None = Field(None, description="bearer token required by the API when set")
    cors_origins: list[str] = Field(default_factory=list, description="origins allowed by CORS")
