#!/usr/bin/env bash
# A real `docker compose --profile sim up` of the stack, checked from the host over 127.0.0.1, then
# torn down (`down -v`). The checks (tests/deploy, run with the host's .venv): the router relays
# between host clients, every service of the sim profile answers `hitchview health`, and the
# simulated drive comes out as BEV images (the first within 120 s) and fused orientations.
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
# The recorder's files go to a folder of its own, removed afterwards (not the checkout's recordings/).
export HITCHVIEW_RECORDINGS="${HITCHVIEW_RECORDINGS:-$(mktemp -d)}"
PROFILE=sim
# The host's Python with the project (the .venv of `make setup`; HITCHVIEW_PYTHON overrides it).
PY="${HITCHVIEW_PYTHON:-$ROOT/.venv/bin/python}"
IMAGE="${IMAGE:-hitchview:0.1.0}"
DOCKERD_WAIT_S=60
# Bounds, so that CI stays short: every service healthy (health checks every 30 s on engines before
# 25, which ignore start_interval), then the tests' own waits (the first BEV within 120 s).
UP_WAIT_S=180
started_s=$SECONDS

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

compose() { (cd "$ROOT" && docker compose --profile "$PROFILE" "$@"); }

cleanup() {
    status=$?
    if [ "$status" -ne 0 ] && docker info >/dev/null 2>&1; then
        log "failed: the stack's state and its last log lines"
        compose ps -a || true
        compose logs --no-color --tail 20 || true
    fi
    compose down -v --timeout 5 >/dev/null 2>&1 || true
    rm -rf "$HITCHVIEW_RECORDINGS" 2>/dev/null || true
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

IMAGE="$IMAGE" HITCHVIEW_PYTHON="$PY" "$ROOT/deploy/docker/build-images.sh"

cd "$ROOT"
log "docker compose --profile $PROFILE up (router on $HITCHVIEW_ROUTER)"
up_s=$SECONDS
compose up -d --wait --wait-timeout "$UP_WAIT_S"
log "every service healthy after $((SECONDS - up_s)) s"
HITCHVIEW_COMPOSE_ROUTER="$HITCHVIEW_ROUTER" "$PY" -m pytest tests/deploy
log "docker compose --profile $PROFILE down -v"
compose down -v --timeout 5
size=$(docker image inspect -f '{{.Size}}' "$IMAGE")
log "image $IMAGE: $size bytes ($((size / 1000000)) MB)"
log "ok in $((SECONDS - started_s)) s"
