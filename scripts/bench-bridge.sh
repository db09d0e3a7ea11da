#!/usr/bin/env bash
# Realtime benchmark of the I/O bridge (issue 11): the default scenario at 4 kHz for
# DURATION seconds (default 60) with the emulator (`--plant emulator`) and through the wire
# (`--plant bridge`: UDP on loopback to a local `rsm-hil io-endpoint`), alternating, ROUNDS
# times (default 1), in the same run of the script so that both see the same host. Prints
# one Markdown table row per run: turnaround p50/p99/p99.9/max, the wire's estimated time
# each way (half the wire round trip), deadline misses per 100k and the load average at the
# start of the run. Like scripts/bench-realtime.sh it raises run.max_consecutive_misses so a
# host stall is counted, not stopped at.
#
#   scripts/bench-bridge.sh              # 2 runs of 60 s, the default wait strategy (yield)
#   DURATION=10 ROUNDS=3 scripts/bench-bridge.sh
#   STRATEGY=spin PLACEMENT=none scripts/bench-bridge.sh   # run.wait.realtime for both and
#                                        # run.realtime.placement (a polling wait needs CPUs of
#                                        # their own for the two sides: "none")
set -euo pipefail
cd "$(dirname "$0")/.."
duration="${DURATION:-60}"
rounds="${ROUNDS:-1}"
cargo build --release --quiet
bin="${CARGO_TARGET_DIR:-target}/release/rsm-hil"
scratch="$(mktemp -d)"
trap 'rm -rf "$scratch"' EXIT
config="$scratch/config.toml"
"$bin" config check config/default.toml |
  sed -e "s/^max_consecutive_misses = .*/max_consecutive_misses = 1000000/" \
      -e "s/^realtime = .*/realtime = \"${STRATEGY:-yield}\"/" \
      -e "s/^placement = .*/placement = \"${PLACEMENT:-shared_cpu}\"/" >"$config"
echo "CPU: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ *//'), $(nproc) CPUs; wait strategy ${STRATEGY:-yield}, placement ${PLACEMENT:-shared_cpu}"
echo "| plant side | cycles | misses per 100k | turnaround p50 us | p99 | p99.9 | max | wire in p50 / p99 us | wire out p50 / p99 us | load avg |"
echo "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"
for round in $(seq "$rounds"); do
  for plant in emulator bridge; do
    load="$(cut -d' ' -f1 /proc/loadavg)"
    summary="$("$bin" run --config "$config" --plant "$plant" --duration "$duration" \
      --record "$scratch/run.mcap" --json 2>"$scratch/stderr" | tail -n 1)" || {
      echo "run failed ($plant, round $round):" >&2
      cat "$scratch/stderr" >&2
      exit 1
    }
    rm -f "$scratch/run.mcap"
    python3 - "$plant" "$load" "$summary" <<'PY'
import json, sys
plant, load, summary = sys.argv[1:4]
s = json.loads(summary)
t = s["turnaround_us"]
per_100k = s["deadline_misses"] * 1e5 / max(s["cycles"], 1)
w = s.get("wire") or {}
def pair(key):
    if not w:
        return "-"
    return f"{w[key]['p50']:.1f} / {w[key]['p99']:.1f}"
print(f"| {plant} | {s['cycles']} | {per_100k:.0f} | {t['p50']:.1f} | {t['p99']:.1f} | "
      f"{t['p999']:.1f} | {t['max']:.0f} | {pair('wire_in_us')} | {pair('wire_out_us')} | {load} |")
PY
  done
done
