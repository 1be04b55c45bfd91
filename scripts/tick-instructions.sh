#!/usr/bin/env bash
# Instructions per call of each stage of the controller tick, by callgrind (stable on a noisy
# machine, unlike seconds): `pursuit bench ROBOT --ticks N --stage S` is counted for two N and
# the difference divided by the difference of N, so the set-up (model, inputs) cancels.
#
#   scripts/tick-instructions.sh [ROBOT] [N] [INPUTS]
#
# ROBOT: a preset or URDF (default kr30-3); INPUTS: `random` (default) or `regular` (see
# `pursuit bench --help`).
#
# Prints one line per stage (cumulative: a stage includes the ones before it) and the
# increments. Needs valgrind; uses target/release/pursuit (cargo build --release first).
set -euo pipefail
robot=${1:-kr30-3}
n=${2:-2000}
inputs=${3:-random}
bin=${PURSUIT_BIN:-target/release/pursuit}
count() { # stage ticks -> instructions of the whole process
    valgrind --tool=callgrind --callgrind-out-file=/dev/null "$bin" bench "$robot" \
        --ticks "$2" --stage "$1" --inputs "$inputs" 2>&1 >/dev/null | sed -n 's/.*Collected : \([0-9]*\).*/\1/p'
}
prev=""
for stage in empty kinematics prepare tune law tick; do
    a=$(count "$stage" "$n")
    b=$(count "$stage" $((2 * n)))
    per=$(( (b - a) / n ))
    if [ -n "$prev" ]; then
        echo "$stage $per (+$((per - prev)))"
    else
        echo "$stage $per"
    fi
    prev=$per
done
