#!/usr/bin/env bash
# The test suite built with AddressSanitizer + UndefinedBehaviorSanitizer (gcc), run by ctest.
# Any finding aborts its test (-fno-sanitize-recover=all, halt_on_error=1), so zero findings is
# a green run. -O1 -g1: the sanitizers' usual level, quick to build and fast enough to run; line
# tables only (-g1), which is all a sanitizer report needs (function, file and line per frame)
# and halves the objects (test_collisions.o 18.2 → 8.5 MB), so the build and its links are faster.
# Excluded: consumer_find_package (it links the installed, instrumented static libraries into an
# outside project built without sanitizers; packaging is tested by the Release run), the
# benchmarks, the Node.js glTF checks (they run our exporter's output through the validator and
# three.js; the exporter itself is tested here by test_gltf_animation) and the hour-long storm
# soak and the storm-hour tests (Release only: under ASan the birch's storm hour alone takes
# 113 s here; the sanitizers see the same integrator code in every other sim test).
# Environment: TREECAGE_ASAN_BUILD_DIR (default build-asan/), JOBS.
set -euo pipefail

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
build=${TREECAGE_ASAN_BUILD_DIR:-$root/build-asan}
jobs=${JOBS:-$(nproc)}
start=$(date +%s)

export ASAN_OPTIONS=halt_on_error=1:abort_on_error=1:detect_leaks=1:detect_stack_use_after_return=1:strict_init_order=1:check_initialization_order=1
export UBSAN_OPTIONS=halt_on_error=1:abort_on_error=1:print_stacktrace=1
export LSAN_OPTIONS=suppressions=$root/.ci/lsan.supp:print_suppressions=0
# Tests are listed when ctest starts (PRE_TEST discovery), not after each link, so a build
# does not run instrumented programs.

echo "== configuring $build (RelWithDebInfo -O1, address,undefined)"
source "$root/.ci/compiler_cache.sh"
cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE=RelWithDebInfo "${launcher[@]}" \
    "-DCMAKE_CXX_FLAGS_RELWITHDEBINFO=-O1 -g1" \
    -DTREECAGE_SANITIZE=address,undefined -DTREECAGE_WARNINGS_AS_ERRORS=ON \
    -DTREECAGE_BUILD_BENCHMARKS=OFF -DCMAKE_GTEST_DISCOVER_TESTS_DISCOVERY_MODE=PRE_TEST >/dev/null
echo "== building with $jobs jobs"
cmake --build "$build" -j"$jobs"
echo "== running every test under the sanitizers"
excluded="consumer|gltf_check"
ctest --test-dir "$build" --output-on-failure -j"$jobs" --timeout 1800 \
    -LE "$excluded|viewer|opengl" -E "Soak\.|StormHour\."
# The OpenGL tests and demos: the Mesa driver that Xvfb's GLX loads keeps allocations until exit
# and is unloaded before LeakSanitizer looks, so its leaks show as "<unknown module>" that no
# suppression can name. Leak checking is off for these programs only; every other check
# (addresses, bounds, use after free, undefined behaviour) stays on. -noreset: see bootstrap.sh.
echo "== the OpenGL tests and demos (leak checking off: the GL driver's, see above)"
ASAN_OPTIONS="$ASAN_OPTIONS:detect_leaks=0" TREECAGE_REQUIRE_DISPLAY=1 \
    xvfb-run -a -s "-screen 0 1280x1024x24 -noreset" \
    ctest --test-dir "$build" --output-on-failure -j"$jobs" --timeout 1800 -L "viewer|opengl" \
    -LE "$excluded"
echo "== sanitizers: no findings ($(($(date +%s) - start)) s)"
