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
# Package sources come from the host's own configuration, never from a host named here: the Debian
# mirror is the one apt's sources (sources.list or deb822 .sources) give for $SUITE, pip's index
# whatever the host's pip configuration says (pip.conf, PIP_INDEX_URL, PIP_FIND_LINKS, ...).
# MIRROR overrides the first, e.g. on a host without apt.
host_mirror() {
    command -v apt-get >/dev/null || return 0
    apt-get indextargets --no-release-info --format '$(REPO_URI) $(RELEASE)' 2>/dev/null \
        | awk -v suite="$SUITE" '$2 == suite { sub("/$", "", $1); print $1; exit }'
}
MIRROR="${MIRROR:-$(host_mirror)}"
BUILD="$ROOT/build"
# The host's Python with pip (the project's .venv; HITCHVIEW_PYTHON overrides it).
PY="${HITCHVIEW_PYTHON:-$ROOT/.venv/bin/python}"

if ! docker image inspect "$BASE_IMAGE" >/dev/null 2>&1; then
    if [ -z "$MIRROR" ]; then
        echo "build-images: no Debian mirror for $SUITE in apt's sources on this host; set MIRROR=URL" >&2
        exit 1
    fi
    echo "build-images: making $BASE_IMAGE with debootstrap ($SUITE from $MIRROR)"
    rootfs="$(mktemp -d)"
    trap 'rm -rf "$rootfs"' EXIT
    debootstrap --variant=minbase --include=python3,python3-venv "$SUITE" "$rootfs" "$MIRROR" >/dev/null
    tar -C "$rootfs" -c . | docker import - "$BASE_IMAGE" >/dev/null
fi

echo "build-images: wheelhouse in $BUILD/wheelhouse"
# setuptools builds in build/lib: a stale copy there would slip files long deleted into the wheel.
rm -rf "$BUILD/wheelhouse" "$BUILD/lib"
"$PY" -m pip wheel --quiet --wheel-dir "$BUILD/wheelhouse" "$ROOT"

echo "build-images: $IMAGE"
docker build --quiet --build-arg BASE_IMAGE="$BASE_IMAGE" -f "$ROOT/deploy/docker/Dockerfile" -t "$IMAGE" "$ROOT" >/dev/null
echo "build-images: done"
