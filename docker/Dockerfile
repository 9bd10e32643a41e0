# syntax=docker/dockerfile:1
# voxcast image: the service on headless EGL. One image for both kinds of host:
#   CPU host   Mesa's EGL + llvmpipe (from scripts/apt-runtime.txt) render in software.
#   GPU host   the NVIDIA container runtime mounts the driver's libEGL_nvidia.so.0 into the container; the glvnd
#              vendor file below makes libEGL try it first (10_ sorts before Mesa's 50_), so EGL device 0 is
#              the GPU when one is visible, and llvmpipe otherwise.
# Build from the repository root:  docker build -f docker/Dockerfile -t voxcast:0.1.0 .
# See docker/README.md for running it (compose profiles cpu / gpu) and every setting.

# Pinned by version (Python 3.11, Debian 12 "bookworm": the Debian release whose Mesa the tests run on).
ARG PYTHON_IMAGE=python:3.11.14-slim-bookworm

# ---- build: a virtual environment with the project installed -------------------------------------------
FROM ${PYTHON_IMAGE} AS build
SHELL ["/bin/bash", "-o", "pipefail", "-c"]
ENV PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_NO_CACHE_DIR=1
RUN python -m venv /opt/venv && /opt/venv/bin/pip install --no-cache-dir pip==26.3
WORKDIR /app
# Dependencies first, in their own layer, so that a change to the code does not download them again: exactly
# the versions and files of the lock (scripts/lock.sh makes it from pyproject.toml; pip checks every hash).
COPY docker/requirements.lock ./
RUN /opt/venv/bin/pip install --no-cache-dir --require-hashes --only-binary=:all: -r requirements.lock
COPY . .
# Installed as scripts/setup.sh installs it (editable, from pyproject.toml): shaders/ and web/ live beside the
# package, not in it, and the code finds them relative to server/, so the tree stays at /app as it is in git.
RUN /opt/venv/bin/pip install --no-cache-dir --no-deps -e . \
 && python -m compileall -q server

# ---- runtime --------------------------------------------------------------------------------------------
FROM ${PYTHON_IMAGE} AS runtime
SHELL ["/bin/bash", "-o", "pipefail", "-c"]
# The same Debian package list as scripts/setup.sh. Versions come from the pinned Debian release (bookworm
# and its security updates): Debian removes superseded versions, so an exact pin would break the build.
COPY scripts/apt-runtime.txt /tmp/apt-runtime.txt
# hadolint ignore=DL3008
RUN apt-get update \
 && grep -v '^\s*#' /tmp/apt-runtime.txt | awk 'NF' \
      | xargs --no-run-if-empty apt-get install -y --no-install-recommends \
 && rm -rf /var/lib/apt/lists/* /tmp/apt-runtime.txt
# glvnd's EGL vendor entry for the NVIDIA driver the container runtime provides (absent on CPU hosts: then
# libEGL skips it and uses Mesa). "graphics" is the capability that makes the runtime mount the EGL driver.
COPY docker/egl/10_nvidia.json /usr/share/glvnd/egl_vendor.d/10_nvidia.json
ENV NVIDIA_DRIVER_CAPABILITIES=compute,utility,graphics

RUN groupadd --system --gid 10001 voxcast \
 && useradd --system --uid 10001 --gid voxcast --create-home --home-dir /home/voxcast --shell /usr/sbin/nologin voxcast \
 && install -d -o voxcast -g voxcast -m 0750 /data
COPY --from=build /opt/venv /opt/venv
COPY --from=build /app /app
COPY --chmod=0755 docker/entrypoint.sh docker/healthcheck.py /opt/voxcast/

ENV PATH=/opt/venv/bin:$PATH \
    PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    VOXCAST_HOST=0.0.0.0 \
    VOXCAST_PORT=8000 \
    VOXCAST_DATA_DIR=/data
WORKDIR /app
USER 10001:10001
EXPOSE 8000
HEALTHCHECK --interval=30s --timeout=5s --start-period=60s --retries=3 \
  CMD ["python3", "/opt/voxcast/healthcheck.py"]
ENTRYPOINT ["/opt/voxcast/entrypoint.sh"]
CMD []
