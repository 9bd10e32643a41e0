#!/usr/bin/env bash
# CI step: build docker/Dockerfile for real and run the service from the built image (/healthz, one render).
#
# No Docker engine exists here and no registry is reachable, so the base image is made from Debian's own
# packages (debootstrap: Python 3.11 on bookworm, tagged as the Dockerfile's --build-arg names it) and the
# image is built by podman with chroot isolation (crun/runc cannot set up cgroups in this sandbox). Running a
# container fails here too (no rlimits), so the image's filesystem is mounted and the entrypoint started in
# it with chroot, as uid 10001, with a clean environment: the same files, user and command a container runs.
#
# Cached between runs where the machine keeps them: the base image and the dependency layer (podman's image
# store; the layer is rebuilt only when docker/requirements.lock changes). Needs root (CI runs as root).
#   scripts/image-check.sh            build voxcast:ci and check it
set -euo pipefail
cd "$(dirname "$0")/.."
tag=${VOXCAST_IMAGE_TAG:-voxcast:ci}
base=localhost/python:3.11-bookworm-local
say() { printf 'image-check: %s\n' "$*"; }
t_start=$(date +%s)

missing=()
for pkg in podman debootstrap; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
done
if [ ${#missing[@]} -gt 0 ]; then
  say "installing ${missing[*]}"
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

if podman image exists "$base"; then
  say "base image $base: cached"
else
  # the mirror apt itself uses on this machine
  mirror=$(awk '/^URIs:/ {print $2; exit}' /etc/apt/sources.list.d/debian.sources 2>/dev/null || true)
  [ -n "$mirror" ] || mirror=$(awk '/^deb / {print $2; exit}' /etc/apt/sources.list)
  rootfs=$(mktemp -d)
  say "base image $base: debootstrap bookworm from $mirror"
  debootstrap --variant=minbase --include=python3,python3-venv,ca-certificates bookworm "$rootfs" "$mirror" \
    >"$rootfs.log" 2>&1 || { tail -20 "$rootfs.log"; exit 1; }
  ln -sf python3 "$rootfs/usr/bin/python"  # the official image's `python`
  tar -C "$rootfs" -c . | podman import - "$base" >/dev/null
  rm -rf "$rootfs" "$rootfs.log"
fi
t_base=$(date +%s)

ca=/etc/ssl/certs/ca-certificates.crt  # pip reaches the package index through this network's proxy
podman build --isolation chroot --format docker --network host --volume "$ca:$ca:ro" \
  --build-arg PYTHON_IMAGE="$base" -f docker/Dockerfile -t "$tag" . >/tmp/voxcast-image-build.log 2>&1 \
  || { tail -40 /tmp/voxcast-image-build.log; exit 1; }
t_build=$(date +%s)
say "built $tag ($(podman image inspect "$tag" --format '{{.Size}}' | awk '{printf "%.0f MB", $1/1e6}'))"

ctr=$(podman create "$tag")
root=$(podman mount "$ctr")
pid=""
cleanup() {
  [ -z "$pid" ] || kill "$pid" 2>/dev/null || true
  umount "$root/proc" 2>/dev/null || true
  umount "$root/dev" 2>/dev/null || true
  podman umount "$ctr" >/dev/null 2>&1 || true
  podman rm -f "$ctr" >/dev/null 2>&1 || true
}
trap cleanup EXIT
mount -t proc proc "$root/proc"
mount --bind /dev "$root/dev"
port=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
# a command in the image's filesystem, as the image's user, with only the image's settings
image_env=(chroot --userspec=10001:10001 "$root" /usr/bin/env -i PATH=/opt/venv/bin:/usr/bin:/bin
  HOME=/home/voxcast VOXCAST_HOST=127.0.0.1 VOXCAST_PORT="$port" VOXCAST_DATA_DIR=/data)
in_image() { "${image_env[@]}" "$@"; }
# chroot, env and the entrypoint each exec the next: $! is the server's pid, and SIGTERM reaches it
"${image_env[@]}" /opt/voxcast/entrypoint.sh >/tmp/voxcast-image-serve.log 2>&1 &
pid=$!
for _ in $(seq 240); do
  if out=$(in_image python3 /opt/voxcast/healthcheck.py); then break; fi
  kill -0 "$pid" 2>/dev/null || { cat /tmp/voxcast-image-serve.log; say "the service exited"; exit 1; }
  sleep 0.5
done
in_image python3 /opt/voxcast/healthcheck.py >/dev/null || { tail -30 /tmp/voxcast-image-serve.log; exit 1; }
say "healthy: $out"
# one render of the demo volume the image ships, checked as a PNG of the asked size
in_image python3 - "$port" <<'PY'
import json, struct, sys, urllib.error, urllib.request
url = f"http://127.0.0.1:{sys.argv[1]}"
volumes = json.load(urllib.request.urlopen(url + "/volumes"))
demo = next(v for v in volumes if v["name"].startswith("demo"))
scene = {"width": 96, "height": 80, "camera": {"position": [0, 400, 0], "target": [0, -17, 0], "up": [0, 0, 1]},
         "transfer_function": {"color": [[0, 1, 1, 1]], "opacity": [[0, 0], [40, 0], [255, 0.8]]}}
req = urllib.request.Request(f"{url}/volumes/{demo['id']}/render", json.dumps(scene).encode(),
                             {"content-type": "application/json"})
try:
    png = urllib.request.urlopen(req).read()
except urllib.error.HTTPError as exc:
    sys.exit(f"image-check: render answered {exc.code}: {exc.read()[:300]!r}")
assert png[:8] == b"\x89PNG\r\n\x1a\n", png[:16]
w, h = struct.unpack(">II", png[16:24])
assert (w, h) == (96, 80), (w, h)
print(f"image-check: rendered the demo volume {demo['dims']}: {len(png)} bytes of PNG, {w}x{h}")
PY
kill -TERM "$pid"
wait "$pid" || true
pid=""
grep -q "Application shutdown complete" /tmp/voxcast-image-serve.log || { tail -20 /tmp/voxcast-image-serve.log; exit 1; }
t_end=$(date +%s)
say "ok: base $((t_base - t_start)) s, build $((t_build - t_base)) s, run + render $((t_end - t_build)) s"
