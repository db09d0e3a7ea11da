#!/usr/bin/env bash
# Realtime benchmark of the HIL process set (issue 5): the default scenario at 4 kHz for
# DURATION seconds (default 60) with each controller wait strategy, without and with
# SCHED_FIFO (priority 80, mlockall), one run after the other. Prints one Markdown table row
# per run: cycles, deadline misses (and per 100k cycles), turnaround p50/p99/p99.9/max, and
# the load average at the start of the run (the VM is shared: read the rows together).
# The benchmark counts misses rather than stopping at them: it raises
# run.max_consecutive_misses to 1000000, so a host stall longer than 10 periods (which
# sends a normal run to the safe state) is counted and survived.
#
#   scripts/bench-realtime.sh            # 6 runs of 60 s
#   DURATION=10 scripts/bench-realtime.sh
#
# Builds the release binary first. Recordings go to a temporary directory (removed at the
# end). Needs permission for SCHED_FIFO and mlockall for the FIFO rows (root here);
# otherwise the processes warn and those rows run with normal scheduling.
set -euo pipefail
cd "$(dirname "$0")/.."
duration="${DURATION:-60}"
cargo build --release --quiet
bin="${CARGO_TARGET_DIR:-target}/release/rsm-hil"
scratch="$(mktemp -d)"
trap 'rm -rf "$scratch"' EXIT
echo "| wait strategy | SCHED_FIFO | cycles | misses | per 100k | p50 us | p99 us | p99.9 us | max us | load avg |"
echo "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"
for fifo in 0 80; do
  for strategy in spin event sleep_spin; do
    config="$scratch/$strategy-$fifo.toml"
    mlock=false
    if [ "$fifo" -gt 0 ]; then mlock=true; fi
    # The resolved configuration (absolute paths) with this run's settings.
    "$bin" config check config/default.toml |
      sed -e "s/^strategy = .*/strategy = \"$strategy\"/" \
          -e "s/^sched_fifo_priority = .*/sched_fifo_priority = $fifo/" \
          -e "s/^mlockall = .*/mlockall = $mlock/" \
          -e "s/^max_consecutive_misses = .*/max_consecutive_misses = 1000000/" >"$config"
    load="$(cut -d' ' -f1 /proc/loadavg)"
    summary="$("$bin" run --config "$config" --duration "$duration" \
      --record "$scratch/run.mcap" --json 2>"$scratch/stderr" | tail -n 1)" || {
      echo "run failed ($strategy, fifo $fifo):" >&2
      cat "$scratch/stderr" >&2
      exit 1
    }
    rm -f "$scratch/run.mcap"
    python3 - "$strategy" "$fifo" "$load" "$summary" <<'PY'
import json, sys
strategy, fifo, load, summary = sys.argv[1:5]
s = json.loads(summary)
t = s["turnaround_us"]
per_100k = s["deadline_misses"] * 1e5 / max(s["cycles"], 1)
fifo_text = f"priority {fifo} + mlockall" if fifo != "0" else "no"
print(f"| {strategy} | {fifo_text} | {s['cycles']} | {s['deadline_misses']} | {per_100k:.0f} | "
      f"{t['p50']:.1f} | {t['p99']:.1f} | {t['p999']:.1f} | {t['max']:.0f} | {load} |")
PY
  done
done
