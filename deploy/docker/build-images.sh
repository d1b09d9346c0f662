#!/usr/bin/env bash
# Build the HitchView image without any container registry (../shared/docker.md):
#   1. the base image from Debian's packages with debootstrap (once; kept as hitchview-base:bookworm),
#   2. a wheelhouse of the project and its pinned dependencies, made on the host,
#   3. `docker build` installing from that wheelhouse only.
# Needs: a running Docker engine, debootstrap, and the project's .venv (make setup).
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/../.." && pwd)"
BASE_IMAGE="${BASE_IMAGE:-hitchview-base:bookworm}"
IMAGE="${IMAGE:-hitchview:0.1.0}"
SUITE="${SUITE:-bookworm}"
MIRROR="${MIRROR:-$(sed -n 's/^URIs: *\(http[^ ]*debian\)$/\1/p' /etc/apt/sources.list.d/debian.sources 2>/dev/null | head -1)}"
MIRROR="${MIRROR:-http://deb.debian.org/debian}"
BUILD="$ROOT/build"

if ! docker image inspect "$BASE_IMAGE" >/dev/null 2>&1; then
    echo "build-images: making $BASE_IMAGE with debootstrap ($SUITE from $MIRROR)"
    rootfs="$(mktemp -d)"
    trap 'rm -rf "$rootfs"' EXIT
    debootstrap --variant=minbase --include=python3,python3-venv "$SUITE" "$rootfs" "$MIRROR" >/dev/null
    tar -C "$rootfs" -c . | docker import - "$BASE_IMAGE" >/dev/null
fi

echo "build-images: wheelhouse in $BUILD/wheelhouse"
# setuptools builds in build/lib: a stale copy there would slip files long deleted into the wheel.
rm -rf "$BUILD/wheelhouse" "$BUILD/lib"
"$ROOT/.venv/bin/python" -m pip wheel --quiet --wheel-dir "$BUILD/wheelhouse" "$ROOT"

echo "build-images: $IMAGE"
docker build --quiet --build-arg BASE_IMAGE="$BASE_IMAGE" -f "$ROOT/deploy/docker/Dockerfile" -t "$IMAGE" "$ROOT" >/dev/null
echo "build-images: done"
