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
    # The viewer and headless rendering: GL loader, Dear ImGui, a virtual display, videos.
    libepoxy-dev libimgui-dev xvfb xauth xdotool libgl1-mesa-dri ffmpeg
    # The reliability gates (.ci/sanitize.sh, .ci/fuzz.sh): clang's libFuzzer and sanitizers.
    clang libclang-rt-14-dev libomp-dev
    # A compiler cache for repeated builds on one machine (.ci/compiler_cache.sh).
    ccache
)
# glTF checks run the Khronos validator and three.js under Node.js (tests/gltf_check/).
if ! command -v node >/dev/null 2>&1 || ! command -v npm >/dev/null 2>&1; then
    packages+=(nodejs npm)
fi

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

# libgomp's default active waiting starves the other thread on a busy machine (docs/simulation.md).
export OMP_WAIT_POLICY=${OMP_WAIT_POLICY:-passive}

werror=OFF
if [ "${CI:-}" = "true" ]; then werror=ON; fi
echo "== configuring $build (Release, warnings as errors: $werror)"
source "$root/.ci/compiler_cache.sh"
cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE=Release -DTREECAGE_WARNINGS_AS_ERRORS=$werror \
    "${launcher[@]}" >/dev/null
echo "== building with $jobs jobs"
cmake --build "$build" -j"$jobs"

treecage="$build/demos/treecage"
if [ "$mode" = main ]; then
    mkdir -p "$out"
    echo "== main job: the default tree, and 10 s of it in a strong wind"
    "$treecage" generate --out "$out/default-tree.glb" --picture "$out/default-tree.png"
    "$treecage" wind --seconds 10 --fps 30 --encoding cage \
        --out "$out/default-tree-wind.glb" --picture "$out/default-tree-wind.png"
    echo "== wrote $out/default-tree-wind.glb (animated glTF) with the preview" \
        "$out/default-tree-wind.png, and the rest tree $out/default-tree.glb ($out/default-tree.png)"
else
    echo "== running every test (rendering tests on a virtual display)"
    # TREECAGE_REQUIRE_DISPLAY: a rendering test that cannot open a display fails, not skips.
    # -noreset: by default Xvfb resets whenever its last client disconnects, and a test that
    # connects during the reset cannot open the display (6 of 300 connections from two parallel
    # loops of short clients failed; none with -noreset).
    TREECAGE_REQUIRE_DISPLAY=1 xvfb-run -a -s "-screen 0 1280x1024x24 -noreset" \
        ctest --test-dir "$build" --output-on-failure -j"$jobs" --timeout 900
fi
