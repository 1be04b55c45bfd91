#!/usr/bin/env bash
# Instructions per call of each stage of the controller tick, by callgrind (stable on a noisy
# machine, unlike seconds): a thin wrapper of `pursuit bench ROBOT --instructions N`, which
# counts `pursuit bench ROBOT --ticks N --stage S` for N and 2N calls and divides the difference
# by N (the set-up cancels).
#
#   scripts/tick-instructions.sh [ROBOT] [N] [INPUTS]
#
# ROBOT: a preset or URDF (default kr30-3); INPUTS: `random` (default) or `regular` (see
# `pursuit bench --help`). Prints the whole tick (minus the empty loop) and each stage alone.
# Needs valgrind; uses target/release/pursuit (cargo build --release first).
set -euo pipefail
robot=${1:-kr30-3}
n=${2:-2000}
inputs=${3:-random}
bin=${PURSUIT_BIN:-target/release/pursuit}
# one timed call per stage: the timings are not the point here
"$bin" bench "$robot" --inputs "$inputs" --instructions "$n" --batch 1 --batches 1 2>/dev/null |
    sed -n '/instructions per tick/,$p'
