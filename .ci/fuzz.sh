#!/usr/bin/env bash
# Builds the libFuzzer harnesses (tests/fuzz/, clang, ASan + UBSan) and runs each one for a
# bounded time from its seed corpus (tests/fuzz/corpus/<harness>/), after replaying the seeds
# and the saved regressions through ctest. New inputs go to <build>/corpus/<harness>/ (the
# repository's corpus is not touched); a crash leaves its input in <build>/artifacts/ and fails
# the run. Reproduce one with: <build>/tests/fuzz/fuzz_<harness> <input file>.
# Warnings are not errors here: -Werror is the gcc builds' gate; clang's extra warnings are
# reported, not fatal.
# Environment: FUZZ_SECONDS per harness (default 45), FUZZ_HARNESSES (default: all),
# TREECAGE_FUZZ_BUILD_DIR (default build-fuzz/), JOBS.
set -euo pipefail

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
build=${TREECAGE_FUZZ_BUILD_DIR:-$root/build-fuzz}
seconds=${FUZZ_SECONDS:-45}
harnesses=${FUZZ_HARNESSES:-"gltf_import obj_import skeleton_file cage_edits cli"}
jobs=${JOBS:-$(nproc)}
start=$(date +%s)

export ASAN_OPTIONS=halt_on_error=1:abort_on_error=1:detect_leaks=1
export UBSAN_OPTIONS=halt_on_error=1:abort_on_error=1:print_stacktrace=1

echo "== configuring $build (clang, libFuzzer, address,undefined)"
source "$root/.ci/compiler_cache.sh"
CC=clang CXX=clang++ cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE=RelWithDebInfo "${launcher[@]}" \
    "-DCMAKE_CXX_FLAGS_RELWITHDEBINFO=-O1 -g1" -DTREECAGE_FUZZ=ON \
    -DTREECAGE_SANITIZE=address,undefined -DTREECAGE_WARNINGS_AS_ERRORS=OFF \
    -DTREECAGE_BUILD_BENCHMARKS=OFF >/dev/null
echo "== building the harnesses with $jobs jobs"
cmake --build "$build" -j"$jobs" --target fuzz_harnesses
echo "== replaying the seed corpus and the regressions"
ctest --test-dir "$build" --output-on-failure -L fuzz

mkdir -p "$build/artifacts"
for harness in $harnesses; do
    corpus="$build/corpus/$harness"
    mkdir -p "$corpus"
    max_len=4096
    if [ "$harness" = gltf_import ]; then max_len=65536; fi
    dict=()
    if [ -f "$root/tests/fuzz/$harness.dict" ]; then dict=(-dict="$root/tests/fuzz/$harness.dict"); fi
    echo "== fuzzing $harness for $seconds s"
    # libFuzzer writes new inputs into the first corpus folder and reads the seeds from both.
    status=0
    "$build/tests/fuzz/fuzz_$harness" "$corpus" "$root/tests/fuzz/corpus/$harness" \
        -max_total_time="$seconds" -max_len="$max_len" -timeout=20 -rss_limit_mb=2048 \
        -print_final_stats=1 -artifact_prefix="$build/artifacts/$harness-" "${dict[@]}" \
        >"$build/artifacts/$harness.log" 2>&1 || status=$?
    grep -E "^#[0-9]+ +(INITED|DONE)|number_of_executed_units|ERROR|SUMMARY|written to" \
        "$build/artifacts/$harness.log" || true
    if [ "$status" -ne 0 ]; then
        echo "== fuzz_$harness found a crash (exit $status); see $build/artifacts/$harness.log" >&2
        exit 1
    fi
done
echo "== fuzzing: no findings ($(($(date +%s) - start)) s)"
