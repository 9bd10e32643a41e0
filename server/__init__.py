"""voxcast: a volume-rendering service (headless OpenGL ray casting over HTTP)."""

__version__ = "0.1.0"
