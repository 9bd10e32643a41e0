#!/usr/bin/env bash
# Regenerate docker/requirements.lock: every Python package the image installs (pyproject.toml's runtime
# dependencies and what they pull in), pinned with hashes for the image's Python (3.11, Linux x86_64), so
# an image built today and one built next month hold the same code. Run after changing the dependencies;
# tests/unit/test_image_lock.py fails while the lock and pyproject.toml disagree.
set -euo pipefail
cd "$(dirname "$0")/.."
[ -x .venv/bin/uv ] || .venv/bin/pip install -q "uv==0.13.15"   # the resolver (a pinned PyPI wheel)
.venv/bin/uv pip compile pyproject.toml --quiet --generate-hashes --no-header --annotation-style line \
  --python-version 3.11 --python-platform x86_64-unknown-linux-gnu -o docker/requirements.lock
{ echo "# The image's Python dependencies, pinned with hashes: made by scripts/lock.sh from pyproject.toml"
  echo "# (do not edit by hand). docker/Dockerfile installs exactly these, then voxcast itself with --no-deps."
  cat docker/requirements.lock; } > docker/requirements.lock.new
mv docker/requirements.lock.new docker/requirements.lock
