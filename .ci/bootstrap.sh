#!/usr/bin/env bash
# Set-up for a fresh Debian 12 machine, used by the README's two commands and by CI:
#   bash .ci/bootstrap.sh main   install what is missing, build Release, run the main job
#   bash .ci/bootstrap.sh test   install what is missing, build Release, run every test
# Environment: TREECAGE_BUILD_DIR (default build/), TREECAGE_OUT (default out/), JOBS.
set -euo pipefail

mode=${1:-}
case "$mode" in
main | test) ;;
*)
    echo "usage: bash .ci/bootstrap.sh main|test" >&2
    exit 2
    ;;
esac

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
build=${TREECAGE_BUILD_DIR:-$root/build}
out=${TREECAGE_OUT:-$root/out}
jobs=${JOBS:-$(nproc)}

# Debian packages the build, the tests and the demos need.
packages=(
    cmake g++ make pkg-config
    libglm-dev libglfw3-dev libembree-dev libtinygltf-dev nlohmann-json3-dev
    libcli11-dev libstb-dev libeigen3-dev libgtest-dev libgmock-dev
)

missing=()
for package in "${packages[@]}"; do
    if ! dpkg-query -W -f='${Status}' "$package" 2>/dev/null | grep -q "install ok installed"; then
        missing+=("$package")
    fi
done
if ((${#missing[@]})); then
    sudo=""
    if [ "$(id -u)" -ne 0 ]; then sudo=sudo; fi
    echo "== installing: ${missing[*]}"
    $sudo apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi

werror=OFF
if [ "${CI:-}" = "true" ]; then werror=ON; fi
echo "== configuring $build (Release, warnings as errors: $werror)"
cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE=Release -DTREECAGE_WARNINGS_AS_ERRORS=$werror >/dev/null
echo "== building with $jobs jobs"
cmake --build "$build" -j"$jobs"

treecage="$build/demos/treecage"
if [ "$mode" = main ]; then
    mkdir -p "$out"
    echo "== main job: the default tree"
    "$treecage" generate --out "$out/default-tree.glb" --picture "$out/default-tree.png"
    echo "== wrote $out/default-tree.glb and the preview $out/default-tree.png"
else
    echo "== running every test"
    ctest --test-dir "$build" --output-on-failure -j"$jobs" --timeout 900
fi
