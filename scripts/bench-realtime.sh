#!/usr/bin/env bash
# Realtime benchmark of the HIL process set (issues 5 and 12): the default scenario for
# DURATION seconds (default 60) per row, one run after the other, in one table. Each row is
# a wait strategy (`run.wait.realtime`) and a placement (`run.realtime.placement`); the
# first row is the baseline measured in the same run of the script: the previous default
# (event, no placement). Then the rates beyond the paper with the default strategy: 16 kHz
# with the NMPC at N = 2 and 4 kHz at N = 10. Prints per row: cycles, deadline misses (and
# per 100k cycles), turnaround p50/p99/p99.9/max, each percentile's ratio to the baseline,
# and the load average at the start of the run (the VM is shared: read the rows together).
# The benchmark counts misses rather than stopping at them: it raises
# run.max_consecutive_misses to 1000000, so a host stall longer than 10 periods (which sends
# a normal run to the safe state) is counted and survived.
#
#   scripts/bench-realtime.sh                       # 9 runs of 60 s
#   DURATION=10 scripts/bench-realtime.sh
#   ROWS="event:none yield:shared_cpu" RATES=0 scripts/bench-realtime.sh
#   FIFO=80 scripts/bench-realtime.sh               # every row with SCHED_FIFO 80 + mlockall
#
# Builds the release binary first. Recordings go to a temporary directory (removed at the
# end). FIFO rows need permission for SCHED_FIFO and mlockall (root here); otherwise the
# processes warn and run with normal scheduling.
set -euo pipefail
cd "$(dirname "$0")/.."
duration="${DURATION:-60}"
rows="${ROWS:-event:none yield:shared_cpu futex:shared_cpu event:shared_cpu futex:none spin:none sleep_spin:none}"
rates="${RATES:-1}"
fifo="${FIFO:-0}"
cargo build --release --quiet
bin="${CARGO_TARGET_DIR:-target}/release/rsm-hil"
scratch="$(mktemp -d)"
trap 'rm -rf "$scratch"' EXIT
baseline="$scratch/baseline.json"
echo "CPU: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ *//'), $(nproc) CPUs; SCHED_FIFO ${fifo}; ${duration} s per row"
echo "| wait strategy | placement | rate, N | cycles | misses | per 100k | p50 us (x base) | p99 us (x base) | p99.9 us (x base) | max us | load avg |"
echo "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"

# run_row STRATEGY PLACEMENT RATE_HZ N
run_row() {
  local strategy="$1" placement="$2" rate="$3" n="$4"
  local config="$scratch/$strategy-$placement-$rate-$n.toml"
  local mlock=false
  if [ "$fifo" -gt 0 ]; then mlock=true; fi
  # The resolved configuration (absolute paths) with this row's settings.
  "$bin" config check config/default.toml |
    sed -e "s/^realtime = .*/realtime = \"$strategy\"/" \
        -e "s/^placement = .*/placement = \"$placement\"/" \
        -e "s/^shooting_intervals = .*/shooting_intervals = $n/" \
        -e "s/^sched_fifo_priority = .*/sched_fifo_priority = $fifo/" \
        -e "s/^mlockall = .*/mlockall = $mlock/" \
        -e "s/^max_consecutive_misses = .*/max_consecutive_misses = 1000000/" >"$config"
  local load summary
  load="$(cut -d' ' -f1 /proc/loadavg)"
  summary="$("$bin" run --config "$config" --rate-hz "$rate" --duration "$duration" \
    --record "$scratch/run.mcap" --json 2>"$scratch/stderr" | tail -n 1)" || {
    echo "run failed ($strategy, $placement, $rate Hz, N $n):" >&2
    cat "$scratch/stderr" >&2
    exit 1
  }
  rm -f "$scratch/run.mcap"
  if [ ! -s "$baseline" ]; then echo "$summary" >"$baseline"; fi
  python3 - "$strategy" "$placement" "$rate" "$n" "$load" "$summary" "$baseline" <<'PY'
import json, sys
strategy, placement, rate, n, load, summary, baseline = sys.argv[1:8]
s = json.loads(summary)
b = json.load(open(baseline))
t, bt = s["turnaround_us"], b["turnaround_us"]
per_100k = s["deadline_misses"] * 1e5 / max(s["cycles"], 1)
def cell(key):
    ratio = t[key] / bt[key] if bt[key] else float("nan")
    return f"{t[key]:.1f} ({ratio:.2f})"
print(f"| {strategy} | {placement} | {float(rate) / 1000:g} kHz, N={n} | {s['cycles']} | "
      f"{s['deadline_misses']} | {per_100k:.0f} | {cell('p50')} | {cell('p99')} | "
      f"{cell('p999')} | {t['max']:.0f} | {load} |")
PY
}

for row in $rows; do
  run_row "${row%%:*}" "${row##*:}" 4000 2
done
if [ "$rates" != 0 ]; then
  run_row yield shared_cpu 16000 2
  run_row yield shared_cpu 4000 10
fi
