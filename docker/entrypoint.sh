#!/bin/sh
# Container entrypoint: checks the VOXCAST_* environment, maps it to `voxcast serve` flags and exec's the
# server (so it is PID 1's child under `init`, or PID 1, and gets SIGTERM directly).
#
#   entrypoint.sh                 voxcast serve --host H --port P --data D --log-level L
#   entrypoint.sh --flag ...      the same, with the extra flags appended
#   entrypoint.sh CMD ARGS...     exec CMD ARGS... instead (e.g. `voxcast-bench`, `sh`)
#
# Conventions: every message starts with "voxcast-entrypoint:"; an error names the variable, the value and
# what is allowed, and exits 64 (EX_USAGE) before the server starts. A variable that is set but empty counts
# as unset (compose's `${X:-}` produces empties). The other settings (limits, token, CORS) are read by the
# server itself from the environment (server/config.py); they are only checked here, so that a typo fails
# at once with one clear line instead of a traceback. POSIX sh: Debian's /bin/sh is dash.
set -eu

me=voxcast-entrypoint
say() { printf '%s: %s\n' "$me" "$*" >&2; }
die() { say "error: $*"; exit 64; }

# Every setting the server reads (server/config.py Settings, prefix VOXCAST_) plus VOXCAST_LOG_LEVEL, which
# only this script reads. tests/unit/test_docker.py keeps this list equal to Settings' fields.
KNOWN="HOST PORT DATA_DIR MAX_VOLUME_BYTES MAX_UPLOAD_BYTES DEMO_VOLUME MAX_IMAGE_PIXELS MAX_SAMPLES_PER_RAY \
MAX_SAMPLES_PER_FRAME MAX_SHADOW_SAMPLES_PER_FRAME GPU_BUDGET_BYTES RENDER_QUEUE_SIZE GL_DEVICE MARCH TOKEN CORS_ORIGINS LOG_LEVEL \
STORE_URL S3_ENDPOINT_URL CACHE_BYTES CACHE_TTL_S REPLICA_NAME"

# Empty means unset, for every VOXCAST_* variable.
for name in $(env | sed -n 's/^\(VOXCAST_[A-Za-z0-9_]*\)=$/\1/p'); do
  unset "$name"
done

# A misspelt setting would otherwise be ignored silently by the server.
for name in $(env | sed -n 's/^VOXCAST_\([A-Za-z0-9_]*\)=.*/\1/p'); do
  case " $KNOWN " in
    *" $name "*) ;;
    *) say "warning: VOXCAST_$name is not a voxcast setting and is ignored (known: $KNOWN)" ;;
  esac
done

is_uint() { case "$1" in '' | *[!0-9]*) return 1 ;; *) return 0 ;; esac; }

# positive_int NAME: unset, or a whole number >= 1 (a queue of 0 would mean "unbounded" to Python's queue).
positive_int() {
  eval "v=\${$1-}"
  [ -z "$v" ] && return 0
  if ! is_uint "$v" || [ -z "$(printf '%s' "$v" | sed 's/^0*//')" ]; then
    die "$1='$v' must be a whole number >= 1 (digits only, e.g. 1073741824)"
  fi
}

host=${VOXCAST_HOST:-0.0.0.0}
port=${VOXCAST_PORT:-8000}
data=${VOXCAST_DATA_DIR:-/data}
level=${VOXCAST_LOG_LEVEL:-info}

case "$host" in *[[:space:]]*) die "VOXCAST_HOST='$host' must be an address or host name without spaces" ;; esac
if ! is_uint "$port" || [ ${#port} -gt 5 ] || [ "$port" -lt 1 ] || [ "$port" -gt 65535 ]; then
  die "VOXCAST_PORT='$port' must be a whole number from 1 to 65535"
fi
case "$level" in
  critical | error | warning | info | debug | trace) ;;
  *) die "VOXCAST_LOG_LEVEL='$level' must be one of critical, error, warning, info, debug, trace" ;;
esac

for name in VOXCAST_MAX_VOLUME_BYTES VOXCAST_MAX_UPLOAD_BYTES VOXCAST_MAX_IMAGE_PIXELS \
  VOXCAST_MAX_SAMPLES_PER_RAY VOXCAST_GPU_BUDGET_BYTES VOXCAST_RENDER_QUEUE_SIZE VOXCAST_CACHE_BYTES; do
  positive_int "$name"
done

for name in VOXCAST_MAX_SAMPLES_PER_FRAME VOXCAST_MAX_SHADOW_SAMPLES_PER_FRAME; do
  # A positive decimal or scientific number, as pydantic reads a float (4e9, 4000000000, 2.5e9); the
  # mantissa needs a non-zero digit, since 0 or 0e5 is no limit anyone means.
  eval "v=\${$name-}"
  [ -n "$v" ] || continue
  if ! printf '%s\n' "$v" | grep -Eq '^[+]?([0-9]+[.]?[0-9]*|[.][0-9]+)([eE][+-]?[0-9]+)?$' ||
    ! printf '%s\n' "${v%%[eE]*}" | grep -q '[1-9]'; then
    die "$name='$v' must be a positive number (e.g. 4e9)"
  fi
done

if [ -n "${VOXCAST_DEMO_VOLUME-}" ]; then
  case "$(printf '%s' "$VOXCAST_DEMO_VOLUME" | tr '[:upper:]' '[:lower:]')" in
    1 | 0 | true | false | yes | no | on | off | t | f | y | n) ;;
    *) die "VOXCAST_DEMO_VOLUME='$VOXCAST_DEMO_VOLUME' must be true or false (also 1/0, yes/no, on/off)" ;;
  esac
fi

if [ -n "${VOXCAST_STORE_URL-}" ]; then
  case "$VOXCAST_STORE_URL" in
    s3://?*) ;;
    *) die "VOXCAST_STORE_URL='$VOXCAST_STORE_URL' must be s3://BUCKET or s3://BUCKET/PREFIX (unset: the data directory is the store)" ;;
  esac
fi

if [ -n "${VOXCAST_GL_DEVICE-}" ] && ! is_uint "$VOXCAST_GL_DEVICE"; then
  die "VOXCAST_GL_DEVICE='$VOXCAST_GL_DEVICE' must be an EGL device index (0, 1, ...); leave it unset for the first"
fi

if [ -n "${VOXCAST_MARCH-}" ]; then
  case "$VOXCAST_MARCH" in
    fragment | compute) ;;
    *) die "VOXCAST_MARCH='$VOXCAST_MARCH' must be fragment or compute (the ray march's shader stage)" ;;
  esac
fi

if [ -n "${VOXCAST_CORS_ORIGINS-}" ]; then
  python3 -c 'import json, sys
v = json.loads(sys.argv[1])
sys.exit(not (isinstance(v, list) and all(isinstance(o, str) for o in v)))' "$VOXCAST_CORS_ORIGINS" 2>/dev/null ||
    die "VOXCAST_CORS_ORIGINS='$VOXCAST_CORS_ORIGINS' must be a JSON list of origins, e.g. '[\"https://viewer.example\"]'"
fi

# The data directory: created if missing, and it must be writable by this (non-root) user.
if ! mkdir -p "$data" 2>/dev/null || [ ! -d "$data" ]; then
  die "VOXCAST_DATA_DIR='$data' is not a directory and cannot be created by uid $(id -u)"
fi
if [ ! -w "$data" ]; then
  die "VOXCAST_DATA_DIR='$data' is not writable by uid $(id -u) (owner: $(stat -c %u:%g "$data")); use the named volume, or chown a bind-mounted folder to $(id -u):$(id -g)"
fi

if [ -n "${VOXCAST_TOKEN-}" ]; then
  say "auth: on (VOXCAST_TOKEN is set; the API asks for 'Authorization: Bearer <token>')"
  if [ ${#VOXCAST_TOKEN} -lt 16 ]; then
    say "warning: VOXCAST_TOKEN is shorter than 16 characters; use a long random one"
  fi
else
  say "auth: off (VOXCAST_TOKEN not set): anyone who reaches port $port can upload and delete volumes"
fi

# Which GL driver to expect. The server logs the authoritative "GL context: <renderer>" line and /healthz
# reports gl_renderer; this only explains a GPU host that ends up on llvmpipe.
if [ -e /dev/nvidiactl ]; then
  if ldconfig -p 2>/dev/null | grep -q 'libEGL_nvidia\.so\.0'; then
    say "gpu: NVIDIA device and EGL driver present; rendering on the GPU"
  else
    say "warning: an NVIDIA device is visible but libEGL_nvidia.so.0 is not: NVIDIA_DRIVER_CAPABILITIES" \
      "must include 'graphics' (now '${NVIDIA_DRIVER_CAPABILITIES-}'); falling back to Mesa llvmpipe"
  fi
else
  say "gpu: no NVIDIA device visible; rendering on the CPU (Mesa llvmpipe)"
fi

if [ $# -gt 0 ]; then
  case "$1" in
    -*) ;;
    *) exec "$@" ;;
  esac
fi
say "starting: voxcast serve --host $host --port $port --data $data --log-level $level $*"
exec voxcast serve --host "$host" --port "$port" --data "$data" --log-level "$level" "$@"
