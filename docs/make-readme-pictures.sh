#!/usr/bin/env bash
# Makes the README's pictures with the demos' own renderer, so they show what the code does
# today: a still of the default tree in a strong wind, and a growth time-lapse GIF with a breeze
# over it. Run after a build (bash .ci/bootstrap.sh main); needs a display or Xvfb (xvfb-run).
# Usage: bash docs/make-readme-pictures.sh [build-dir]
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
build=${1:-$root/build}
treecage="$build/demos/treecage"
figures="$root/docs/figures"
mkdir -p "$figures"
run=()
if [ -z "${DISPLAY:-}" ]; then run=(xvfb-run -a -s "-screen 0 1280x1024x24 -noreset"); fi
export OMP_WAIT_POLICY=${OMP_WAIT_POLICY:-passive}

"${run[@]}" "$treecage" render apple --clip wind --wind strong --time 4 --width 800 --height 600 \
    --quiet --out "$figures/readme-still.png"
"${run[@]}" "$treecage" render apple --clip grow --growth-seconds 10 --settle 2 --wind breeze \
    --fps 10 --width 320 --height 240 --quiet --video "$figures/readme-growth.gif"
echo "wrote $figures/readme-still.png and $figures/readme-growth.gif"
