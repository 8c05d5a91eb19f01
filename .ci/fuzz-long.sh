#!/usr/bin/env bash
# The fuzz harnesses run long (not in CI): FUZZ_SECONDS per harness, default 1800 (30 min each,
# 2.5 h in all). The corpus grows in <build>/corpus/ from run to run; copy new small inputs that
# add coverage into tests/fuzz/corpus/ by hand (fuzz_<harness> -merge=1 keeps the useful ones),
# and every crash's input into tests/fuzz/regressions/<harness>/.
set -euo pipefail
export FUZZ_SECONDS=${FUZZ_SECONDS:-1800}
exec bash "$(dirname "${BASH_SOURCE[0]}")/fuzz.sh"
