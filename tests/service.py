"""Kept for test modules that import the service runner from here."""

from server.tools.service import Service, free_port  # noqa: F401
