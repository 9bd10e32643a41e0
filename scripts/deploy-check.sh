#!/usr/bin/env bash
# CI step: check what deploys voxcast but cannot run here (no Kubernetes cluster, no Docker engine).
#   - the Helm chart deploy/helm/voxcast: `helm lint --strict`, `helm template` with the default values and
#     with GPU + existing Secrets, each output validated offline against the Kubernetes schemas
#     (kubernetes-validate --strict), and a broken manifest must fail that validation (a control);
#   - the routing layer: the chart's HAProxy configuration and deploy/haproxy/haproxy.cfg both pass
#     `haproxy -c` and route with the same rules;
#   - docker/compose*.yaml loaded by compose's own loader (compose-go: the compose-spec schema).
# Tools are built or installed once and kept under ~/.cache/voxcast-tools (helm from the Go module proxy
# takes minutes on these machines; later runs reuse it).
set -euo pipefail
cd "$(dirname "$0")/.."
say() { printf 'deploy-check: %s\n' "$*"; }
tools=${VOXCAST_TOOLS_DIR:-$HOME/.cache/voxcast-tools}
HELM_VERSION=v4.3.2
export PATH="$PATH:/usr/local/go/bin" GOFLAGS=-mod=mod
mkdir -p "$tools/bin"
t0=$(date +%s)

helm="$tools/bin/helm"
# a stamp names the version built: `go install` leaves helm's own version string at "v4.3"
if [ ! -x "$helm" ] || [ "$(cat "$helm.version" 2>/dev/null)" != "$HELM_VERSION" ]; then
  say "building helm $HELM_VERSION (go install; cached in $tools/bin)"
  GOBIN="$tools/bin" go install "helm.sh/helm/v4/cmd/helm@$HELM_VERSION"
  echo "$HELM_VERSION" >"$helm.version"
fi
check="$tools/bin/composecheck"
sum=$(cat deploy/composecheck/go.mod deploy/composecheck/go.sum deploy/composecheck/main.go | sha256sum | cut -c1-16)
if [ ! -x "$check" ] || [ "$(cat "$check.version" 2>/dev/null)" != "$sum" ]; then  # rebuilt when its source changes
  say "building composecheck (compose-go)"
  (cd deploy/composecheck && go build -o "$check" .)
  echo "$sum" >"$check.version"
fi
venv="$tools/venv"
if ! "$venv/bin/kubernetes-validate" --version 2>/dev/null | grep -q "1.37.0"; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install -q "kubernetes-validate==1.37.0"   # the Kubernetes JSON schemas, offline
fi
command -v haproxy >/dev/null || { apt-get update -qq && apt-get install -y -qq --no-install-recommends haproxy >/dev/null; }
t_tools=$(date +%s)

out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
chart=deploy/helm/voxcast
"$helm" lint --strict "$chart" >"$out/lint.txt" || { cat "$out/lint.txt"; exit 1; }
"$helm" template voxcast "$chart" --namespace render >"$out/default.yaml"
"$helm" template voxcast "$chart" --namespace render --set gpu.enabled=true --set autoscaling.enabled=false \
  --set store.existingSecret=voxcast-store --set token.existingSecret=voxcast-token >"$out/gpu.yaml"
for f in "$out/default.yaml" "$out/gpu.yaml"; do
  "$venv/bin/kubernetes-validate" --strict --quiet "$f" || { say "$(basename "$f"): invalid"; exit 1; }
  say "$(basename "$f"): $(grep -c '^kind:' "$f") resources valid ($(grep '^kind:' "$f" | sort -u | awk '{print $2}' | paste -sd, -))"
done
if "$helm" template voxcast "$chart" --set store.url= >/dev/null 2>&1; then
  say "the chart rendered without a store URL"; exit 1
fi
sed 's/containerPort:/containerPortt:/' "$out/default.yaml" >"$out/broken.yaml"
if "$venv/bin/kubernetes-validate" --strict --quiet "$out/broken.yaml" >/dev/null 2>&1; then
  say "control failed: a misspelt field passed validation"; exit 1
fi

# the router: both HAProxy configurations parse, and route alike (rules compared without their servers)
"$venv/bin/python" - "$out/default.yaml" "$out/router.cfg" <<'PY'
import sys, yaml
docs = [d for d in yaml.safe_load_all(open(sys.argv[1])) if d]
cfg = next(d for d in docs if d["kind"] == "ConfigMap" and d["metadata"]["name"].endswith("-router"))
open(sys.argv[2], "w").write(cfg["data"]["haproxy.cfg"])
PY
haproxy -c -q -f "$out/router.cfg"
VOXCAST_LB_BIND=127.0.0.1:8080 haproxy -c -q -f deploy/haproxy/haproxy.cfg
"$venv/bin/python" - "$out/router.cfg" deploy/haproxy/haproxy.cfg <<'PY'
import sys
def rules(path):
    """frontend voxcast and the three backends, without server lines, binds and comments."""
    out, section = {}, None
    for raw in open(path):
        line = raw.split("#", 1)[0].strip()
        if not raw.startswith((" ", "\t")) and line:
            section = line if line.split()[0] in ("frontend", "backend") else None
            if section: out[section] = []
        elif section and line and not line.startswith(("server", "server-template", "bind")):
            out[section].append(" ".join(line.split()))
    out.pop("frontend health", None)  # the chart's probe endpoint
    return out
chart, local = rules(sys.argv[1]), rules(sys.argv[2])
assert chart == local, {k: (chart.get(k), local.get(k)) for k in chart.keys() | local.keys() if chart.get(k) != local.get(k)}
print(f"deploy-check: router rules equal in the chart and deploy/haproxy ({', '.join(sorted(chart))})")
PY

for f in docker/compose.yaml docker/compose.cluster.yaml; do
  "$check" "$f" cpu gpu >/dev/null || { say "$f: compose refused it"; exit 1; }
  say "$f: valid ($("$check" "$f" cpu gpu | wc -l) services)"
done
t_end=$(date +%s)
say "ok: tools $((t_tools - t0)) s, checks $((t_end - t_tools)) s"
