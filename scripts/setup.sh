#!/usr/bin/env bash
# Set up a fresh Debian machine for voxcast: system packages (when missing), a virtual environment, the
# package and its extras. Idempotent and quick when everything is already there.
#   scripts/setup.sh            runtime only (what `make run` needs)
#   scripts/setup.sh test       runtime + test tools (Chromium, pytest, Playwright, JupyterLab) + the client
set -euo pipefail
cd "$(dirname "$0")/.."
what=${1:-run}

lists=(scripts/apt-runtime.txt)
[ "$what" = test ] && lists+=(scripts/apt-test.txt)
missing=()
for pkg in $(grep -hv '^\s*#' "${lists[@]}" | awk 'NF'); do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing Debian packages: ${missing[*]}"
  sudo=""; [ "$(id -u)" -ne 0 ] && sudo="sudo"
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  echo "setup: creating .venv"
  "$PY" -m venv .venv
  .venv/bin/pip install -q --upgrade pip
fi
extras=""
client=()  # the Python client is its own distribution (client/); the tests drive it against the service
[ "$what" = test ] && extras="[test]" && client=(-e "./client[all]")
stamp=".venv/.installed-$what"
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ] || [ client/pyproject.toml -nt "$stamp" ]; then
  echo "setup: installing voxcast$extras into .venv"
  .venv/bin/pip install -q -e ".$extras" "${client[@]}"
  touch "$stamp"
fi
