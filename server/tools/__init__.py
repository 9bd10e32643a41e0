"""Operator tools behind the `voxcast` CLI (load benchmark)."""
