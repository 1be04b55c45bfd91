#!/usr/bin/env bash
# pursuit's tick beside Pinocchio's, in one run, pinned to one core: times (median of 200
# batches of 1000 calls, three rounds alternating the two programs) and, with valgrind,
# instructions per call (callgrind, N and 2N calls, the difference / N: the set-up cancels).
#
#   scripts/pinocchio-bench.sh [CORE]          CORE: the CPU to pin to (default 1)
#
# Pinocchio 4.1 comes from PyPI (the `pin` wheel with its cmeel prefix: libraries and headers,
# plus `cmeel-eigen` and `cmeel-urdfdom-headers` for the headers it does not ship), installed
# in target/pinocchio-venv; scripts/pinocchio-bench.cpp is compiled against it header-only
# (g++ -O3 -DNDEBUG, no -march: like pursuit's release build) into target/pinocchio-bench.
# Needs python3, g++, network access to PyPI the first time; uses target/release/pursuit
# (cargo build --release first). Robots: the UR5 (tests/data/pinocchio/ur5_robot.urdf) and the
# KR 30-3 (crates/pursuit-core/robots/kr30-3.urdf), frame tool0; pursuit on both input sets of
# `pursuit bench --inputs` (regular tracking ticks, and random configurations).
set -euo pipefail
core=${1:-1}
cd "$(dirname "$0")/.."
venv=target/pinocchio-venv
bench=target/pinocchio-bench
pursuit=${PURSUIT_BIN:-target/release/pursuit}
if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
    "$venv/bin/pip" install --quiet pin==4.1.0 cmeel-eigen cmeel-urdfdom-headers
fi
prefix=$("$venv/bin/python" -c 'import cmeel, sys; print(cmeel.__path__[0] + ".prefix")' 2>/dev/null ||
    echo "$("$venv/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')/cmeel.prefix")
if [ ! -x "$bench" ] || [ scripts/pinocchio-bench.cpp -nt "$bench" ]; then
    g++ -O3 -DNDEBUG -std=c++17 \
        -DBOOST_MPL_LIMIT_LIST_SIZE=30 -DBOOST_MPL_LIMIT_VECTOR_SIZE=30 \
        -DBOOST_MPL_CFG_NO_PREPROCESSED_HEADERS -DBOOST_FUSION_INVOKE_MAX_ARITY=12 \
        -DPINOCCHIO_WITH_URDFDOM -DPINOCCHIO_URDFDOM_HEADERS_MAJOR_VERSION=3 \
        -DPINOCCHIO_URDFDOM_HEADERS_MINOR_VERSION=0 -DPINOCCHIO_URDFDOM_HEADERS_PATCH_VERSION=0 \
        -I"$prefix/include" -I"$prefix/include/eigen3" -I"$prefix/include/urdfdom_headers" \
        -I"$prefix/include/urdfdom" scripts/pinocchio-bench.cpp -o "$bench" \
        -L"$prefix/lib" -lpinocchio_default -lpinocchio_parsers -Wl,-rpath,"$prefix/lib"
fi
json() { python3 -c "import json, sys; d = json.load(sys.stdin); print(d$1)"; }
count() { # command... -> instructions of the whole process
    valgrind --tool=callgrind --callgrind-out-file=/dev/null "$@" 2>&1 >/dev/null |
        sed -n 's/.*Collected : \([0-9]*\).*/\1/p'
}
per_call() { # stage command... (the command takes --ticks N --stage S at the end)
    local stage=$1 n=1000
    shift
    local a b
    a=$(count "$@" --ticks $n --stage "$stage")
    b=$(count "$@" --ticks $((2 * n)) --stage "$stage")
    echo $(((b - a) / n))
}
for robot in tests/data/pinocchio/ur5_robot.urdf crates/pursuit-core/robots/kr30-3.urdf; do
    echo "== $robot (core $core)"
    for round in 1 2 3; do
        p=$(taskset -c "$core" "$bench" "$robot" tool0 2>/dev/null)
        r=$(taskset -c "$core" "$pursuit" bench "$robot" --inputs regular --json 2>/dev/null)
        x=$(taskset -c "$core" "$pursuit" bench "$robot" --json 2>/dev/null)
        pin_kin=$(echo "$p" | json '["fk_j_jdot_ns"]')
        pin_tick=$(echo "$p" | json '["fused_tick_ns"]')
        our_kin=$(echo "$r" | json '["fk_j_jdot_ns"]')
        our_lu=$(echo "$r" | json '["fk_j_jdot_solve_ns"]')
        our_reg=$(echo "$r" | json '["tick_ns"]')
        our_rand=$(echo "$x" | json '["tick_ns"]')
        python3 - "$pin_kin" "$pin_tick" "$our_kin" "$our_lu" "$our_reg" "$our_rand" "$round" <<'EOF'
import sys
pk, pt, ok, ol, orr, ora, rnd = sys.argv[1:]
pk, pt, ok, ol, orr, ora = map(float, (pk, pt, ok, ol, orr, ora))
print(f"round {rnd} [ns]: Pinocchio FK+J+J̇ {pk:.0f}, fused tick {pt:.0f} | pursuit FK+J+J̇ "
      f"{ok:.0f} ({ok / pk:.2f}x), +6x6 LU {ol:.0f} ({ol / pt:.2f}x), tick regular {orr:.0f} "
      f"({orr / pt:.2f}x), tick random {ora:.0f} ({ora / pt:.2f}x)")
EOF
    done
    if command -v valgrind >/dev/null; then
        pe=$(per_call empty "$bench" "$robot" tool0)
        pk=$(per_call kinematics "$bench" "$robot" tool0)
        pt=$(per_call tick "$bench" "$robot" tool0)
        # pursuit counts its own (`pursuit bench --instructions`: the same N / 2N difference,
        # the empty loop subtracted)
        counted() { # inputs -> the report's JSON
            "$pursuit" bench "$robot" --inputs "$1" --instructions 1000 --batch 1 --batches 1 \
                --json 2>/dev/null
        }
        reg=$(counted regular)
        ok=$(echo "$reg" | json '["instructions"]["stages"]["kinematics"]')
        orr=$(echo "$reg" | json '["instructions"]["tick"]')
        ora=$(counted random | json '["instructions"]["tick"]')
        python3 - "$pe" "$pk" "$pt" "$ok" "$orr" "$ora" <<'EOF'
import sys
pe, pk, pt, ok, orr, ora = map(int, sys.argv[1:])
pk, pt = pk - pe, pt - pe
print(f"instructions per call: Pinocchio FK+J+J̇ {pk}, fused tick {pt} | pursuit FK+J+J̇ {ok} "
      f"({ok / pk:.2f}x), tick regular {orr} ({orr / pt:.2f}x), tick random {ora} "
      f"({ora / pt:.2f}x)")
EOF
    fi
done
