#!/usr/bin/env bash
# A real `docker compose up` of the stack, checked from the host over 127.0.0.1, then torn down.
# Sets up what it needs (../shared/docker.md): Debian's docker.io and debootstrap, a Docker
# engine (started here and stopped again if none was running), the Compose v2 plugin built from
# the Go module proxy, and the image (build-images.sh). Run by `make compose-test` and CI.
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/../.." && pwd)"
COMPOSE_VERSION="${COMPOSE_VERSION:-v5.6.0}"
# A system-wide plugin folder the docker CLI searches, so it does not depend on $HOME.
PLUGIN="${COMPOSE_PLUGIN:-/usr/local/lib/docker/cli-plugins/docker-compose}"
: "${HOME:=/root}"
export HOME
# A port of its own, so that a router of a developer's stack on 7447 is left alone.
export HITCHVIEW_ROUTER="${HITCHVIEW_ROUTER:-tcp/127.0.0.1:17447}"
DOCKERD_WAIT_S=60

log() { echo "compose-test: $*"; }

if ! command -v dockerd >/dev/null || ! command -v debootstrap >/dev/null; then
    log "installing docker.io and debootstrap from Debian's packages"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq docker.io debootstrap >/dev/null
fi

started_dockerd=""
if ! docker info >/dev/null 2>&1; then
    log "starting dockerd"
    dockerd >"${TMPDIR:-/tmp}/hitchview-dockerd.log" 2>&1 &
    started_dockerd=$!
    for _ in $(seq "$DOCKERD_WAIT_S"); do docker info >/dev/null 2>&1 && break; sleep 1; done
    docker info >/dev/null 2>&1 || { log "dockerd did not come up"; exit 1; }
fi

cleanup() {
    (cd "$ROOT" && docker compose down --timeout 5 >/dev/null 2>&1) || true
    if [ -n "$started_dockerd" ]; then
        log "stopping the dockerd it started"
        kill "$started_dockerd" 2>/dev/null || true
        wait "$started_dockerd" 2>/dev/null || true
    fi
}
trap cleanup EXIT

if ! docker compose version >/dev/null 2>&1; then
    log "building the docker compose plugin $COMPOSE_VERSION from the Go module proxy"
    src="$(go mod download -json "github.com/docker/compose/v5@$COMPOSE_VERSION" \
        | python3 -c 'import json, sys; print(json.load(sys.stdin)["Dir"])')"
    work="$(mktemp -d)"
    cp -r "$src/." "$work" && chmod -R u+w "$work"
    mkdir -p "$(dirname "$PLUGIN")"
    (cd "$work" && go build -o "$PLUGIN" ./cmd)
    rm -rf "$work"
fi

"$ROOT/deploy/docker/build-images.sh"

cd "$ROOT"
log "docker compose up (router on $HITCHVIEW_ROUTER)"
docker compose up -d --wait --wait-timeout 60
HITCHVIEW_COMPOSE_ROUTER="$HITCHVIEW_ROUTER" "$ROOT/.venv/bin/python" -m pytest tests/deploy
log "ok"
