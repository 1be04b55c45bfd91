#!/usr/bin/env bash
# Real-time smoke run (opt-in, by hand; never part of `cargo test`): `pursuit rsi` against
# `pursuit rsi-sim` on the real 4 ms schedule over 127.0.0.1 for DURATION seconds (default 10),
# then `pursuit live` against `pursuit live-send` for 3 s, and the figures they report: reply
# latency, late replies, missing replies, missed ticks. What counts as good enough is the
# host's business (docs/rsi.md §7; `pursuit rt-check` first); this script only reports.
#
#   scripts/rt-smoke.sh [DURATION] [--rt-priority N] [--cpu N]
set -euo pipefail
cd "$(dirname "$0")/.."
duration="${1:-10}"
shift || true
extra=("$@")
cargo build --release --quiet
bin=target/release/pursuit
out="$(mktemp -d)"
trap 'rm -rf "$out"' EXIT

# RSI: the server on a free port (its first line names it), the simulated controller on the
# real schedule with late-reply counting, as a KR C4 would run it.
"$bin" rsi --listen 127.0.0.1:0 --robot kr30-3 --scenario examples/scenarios/rsi_kr30.toml \
  --window-deg 120 --stats-json "$out/server.json" "${extra[@]}" 2> "$out/server.err" &
server=$!
for _ in $(seq 100); do
  grep -q "listening on udp" "$out/server.err" 2>/dev/null && break
  sleep 0.05
done
addr="$(sed -n 's/.*listening on udp \([^ ]*\).*/\1/p' "$out/server.err" | head -1)"
"$bin" rsi-sim --connect "$addr" --duration "$duration" --window-deg 120 \
  --stats-json "$out/robot.json" "${extra[@]}" 2> "$out/robot.err" || true
wait "$server" || true
echo "== pursuit rsi against pursuit rsi-sim, ${duration} s at 4 ms (real schedule)"
cat "$out/robot.err" | tail -1
python3 - "$out/server.json" "$out/robot.json" <<'PY'
import json, sys
s = json.load(open(sys.argv[1])); r = json.load(open(sys.argv[2]))
print(f"server: {s['replies']} replies, {s['late_replies']} late (> 4 ms), reply latency "
      f"p50/p99/max {s['reply_latency_p50_us']:.0f}/{s['reply_latency_p99_us']:.0f}/"
      f"{s['reply_latency_max_us']:.0f} us")
print(f"robot:  {r['cycles']} cycles, {r['accepted']} accepted, {r['missing_replies']} missing, "
      f"round trip p50/p99/max {r['round_trip_p50_us']:.0f}/{r['round_trip_p99_us']:.0f}/"
      f"{r['round_trip_max_us']:.0f} us, {r['overruns']} overruns of its own")
PY

# live: the controller on the monotonic clock against a sender of the paper's law.
"$bin" live --robot kr30-3-transport --listen 127.0.0.1:0 --robot-sim --no-commands \
  --stats-json "$out/live.json" "${extra[@]}" 2> "$out/live.err" &
live=$!
for _ in $(seq 100); do
  grep -q "listening on" "$out/live.err" 2>/dev/null && break
  sleep 0.05
done
laddr="$(sed -n 's/.*listening on \([^;]*\);.*/\1/p' "$out/live.err" | head -1)"
"$bin" live-send --to "$laddr" --duration 3 2> "$out/send.err"
kill -INT "$live"
wait "$live" || true
echo "== pursuit live against pursuit live-send, 3 s at 4 ms"
python3 - "$out/live.json" <<'PY'
import json, sys
s = json.load(open(sys.argv[1])); t = s["timing"]
print(f"live: {t['ticks']} ticks, {t['missed_ticks']} missed (> 1 period late), "
      f"{t['overruns']} overruns; lateness p50/p99/max {t['lateness']['p50_us']:.0f}/"
      f"{t['lateness']['p99_us']:.0f}/{t['lateness']['max_us']:.0f} us; compute p99 "
      f"{t['compute']['p99_us']:.1f} us; {s['measurements_used']} measurements used")
PY
