#!/usr/bin/env bash
# Live-view benchmark (issue 14): the default scenario, realtime at 4 kHz for DURATION
# seconds (default 60), one run after the other:
#   - without --live (the reference),
#   - with --live and no client,
#   - with --live and a client reading every message of every channel (Python `websockets`),
#   - with --live and a lean client reading every message (RFC 6455 by hand, a few per cent
#     of a CPU: the server's cost without most of the client's, as a viewer on another
#     machine),
#   - with --live and a stalled client (subscribes to every channel, never reads),
#   - without --live, with a CPU-bound process where the client runs (the control: what any
#     load on the other CPU costs the real-time one on this machine).
# Prints one Markdown table row per run: cycles, deadline misses (and per 100k cycles),
# turnaround p50/p99/p99.9/max, messages the client read, the live process's peak RssAnon,
# and the load average at the start of the run (the VM is shared: read the rows together).
# As scripts/bench-realtime.sh it raises run.max_consecutive_misses to 1000000, so a host
# stall is counted and survived.
#
#   scripts/bench-live.sh             # 6 runs of 60 s
#   DURATION=20 scripts/bench-live.sh
#   LIVE_DECIMATE=40 scripts/bench-live.sh   # --live-decimate 40 (watching advice)
#   CASES="off reader" CLIENT_CPUS=0 scripts/bench-live.sh   # some cases; the CPUs of the
#                                     # client and of this script (default: all but the
#                                     # highest, the controller's; CLIENT_CPUS= : no pinning)
#   CONFIG=my.toml scripts/bench-live.sh     # another configuration (default config/default.toml)
#   ROUNDS=3 scripts/bench-live.sh    # the cases in turn, 3 times over (the VM's state drifts
#                                     # within minutes); then per case: the misses of all its
#                                     # cycles, the median percentiles, and their ratio to the
#                                     # reference's (off)
#
# Needs the virtual environment of scripts/setup-python.sh (websockets) for the client.
# Builds the release binaries first (BUILD=0: uses those in target/release). Recordings go to a temporary directory (removed at the
# end).
set -euo pipefail
cd "$(dirname "$0")/.."
duration="${DURATION:-60}"
rounds="${ROUNDS:-1}"
if [ "${BUILD:-1}" != 0 ]; then
  cargo build --release --quiet --bin rsm-hil --bin plant --bin controller --bin recorder --bin live
fi
bin="${CARGO_TARGET_DIR:-target}/release/rsm-hil"
python=.venv/bin/python
client=tests/live_client.py
scratch="$(mktemp -d)"
client_pid=""
cleanup() {
  if [ -n "$client_pid" ]; then kill "$client_pid" 2>/dev/null || true; fi
  rm -rf "$scratch"
}
trap cleanup EXIT
config="$scratch/config.toml"
"$bin" config check "${CONFIG:-config/default.toml}" |
  sed -e "s/^max_consecutive_misses = .*/max_consecutive_misses = 1000000/" >"$config"
port="$("$python" -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')"
url="ws://127.0.0.1:$port"

echo "| live view | cycles | misses | per 100k | p50 us | p99 us | p99.9 us | max us | messages read | live RssAnon peak MB | load avg |"
echo "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"
# The benchmark's own processes (this script's sampling loop and the client) run off the CPU
# of plant and controller (the highest one: run.realtime.placement = "shared_cpu"); when the
# other CPU is busy, the scheduler would put every new process of the script on the real-time
# one, where it preempts the controller for milliseconds (measured: such a run missed as often
# as with a CPU-bound process beside it). The run itself keeps every CPU the script had.
all_cpus="$("$python" -c 'import os; print(",".join(map(str, sorted(os.sched_getaffinity(0)))))')"
client_cpus="${CLIENT_CPUS-$("$python" -c 'import os; c = sorted(os.sched_getaffinity(0)); print(",".join(map(str, c[:-1])))')}"
client_prefix=()
if [ -n "$client_cpus" ]; then
  client_prefix=(taskset -c "$client_cpus")
  taskset -pc "$client_cpus" $$ >/dev/null
fi
# ROUNDS times over the list of cases.
for _round in $(seq "$rounds"); do for case in ${CASES:-off none reader lean stalled busy}; do
  live_args=()
  client_pid=""
  : >"$scratch/client.out"
  if [ "$case" != off ] && [ "$case" != busy ]; then
    live_args=(--live "127.0.0.1:$port" --live-decimate "${LIVE_DECIMATE:-1}")
  fi
  case "$case" in
    reader | lean)
      mode=read
      if [ "$case" = lean ]; then mode=lean; fi
      "${client_prefix[@]}" "$python" "$client" "$mode" "$url" >"$scratch/client.out" 2>/dev/null &
      client_pid=$!
      ;;
    stalled)
      "${client_prefix[@]}" "$python" "$client" stall "$url" "$scratch/ready" >/dev/null 2>&1 &
      client_pid=$!
      ;;
    busy)
      "${client_prefix[@]}" "$python" -c 'while True: pass' &
      client_pid=$!
      ;;
  esac
  if [ -n "$client_pid" ]; then
    # The client prints `connecting` once Python has started; give it that head start.
    sleep 1
  fi
  load="$(cut -d' ' -f1 /proc/loadavg)"
  taskset -c "$all_cpus" "$bin" run --config "$config" --mode realtime --duration "$duration" \
    --record "$scratch/run.mcap" --json "${live_args[@]}" \
    >"$scratch/summary" 2>"$scratch/stderr" &
  run_pid=$!
  # The live process's peak RssAnon (its own memory), sampled every 0.5 s.
  peak_kb=0
  while kill -0 "$run_pid" 2>/dev/null; do
    live_pid="$(pgrep -P "$run_pid" -x live || true)"
    if [ -n "$live_pid" ]; then
      kb="$(awk '/^RssAnon:/ {print $2}' "/proc/$live_pid/status" 2>/dev/null || echo 0)"
      if [ -n "$kb" ] && [ "$kb" -gt "$peak_kb" ]; then peak_kb="$kb"; fi
    fi
    sleep 0.5
  done
  wait "$run_pid" || {
    echo "run failed ($case):" >&2
    cat "$scratch/stderr" >&2
    exit 1
  }
  if [ -n "$client_pid" ]; then
    if [ "$case" = stalled ] || [ "$case" = busy ]; then kill "$client_pid" 2>/dev/null || true; fi
    wait "$client_pid" 2>/dev/null || true
    client_pid=""
  fi
  rm -f "$scratch/run.mcap" "$scratch/ready"
  "$python" - "$case" "$load" "$peak_kb" "$scratch/summary" "$scratch/client.out" "$scratch/rows.jsonl" <<'PY'
import json, sys
case, load, peak_kb, summary_path, client_path, rows_path = sys.argv[1:7]
s = json.loads(open(summary_path).read().strip().splitlines()[-1])
t = s["turnaround_us"]
per_100k = s["deadline_misses"] * 1e5 / max(s["cycles"], 1)
label = {"off": "off (no --live)", "none": "--live, no client",
         "reader": "--live, client reading",
         "lean": "--live, lean client reading", "stalled": "--live, stalled client",
         "busy": "off, a CPU-bound process on the client's CPU"}[case]
read = "-"
lines = open(client_path).read().strip().splitlines()
if case in ("reader", "lean") and lines:
    read = str(json.loads(lines[-1])["frames"])
rss = "-" if case in ("off", "busy") else f"{int(peak_kb) / 1024:.1f}"
print(f"| {label} | {s['cycles']} | {s['deadline_misses']} | {per_100k:.0f} | "
      f"{t['p50']:.1f} | {t['p99']:.1f} | {t['p999']:.1f} | {t['max']:.0f} | {read} | {rss} | {load} |")
with open(rows_path, "a") as f:
    f.write(json.dumps({"case": case, "label": label, "cycles": s["cycles"],
                        "misses": s["deadline_misses"], "p50": t["p50"], "p99": t["p99"],
                        "p999": t["p999"], "max": t["max"]}) + "\n")
PY
done; done
if [ "$rounds" -gt 1 ]; then
  "$python" - "$scratch/rows.jsonl" "$rounds" <<'PY'
import json, statistics, sys
rows = [json.loads(line) for line in open(sys.argv[1])]
cases = list(dict.fromkeys(r["case"] for r in rows))
def median(case, key):
    return statistics.median(r[key] for r in rows if r["case"] == case)
print()
print(f"Per case over {sys.argv[2]} rounds (misses of all its cycles; median percentiles; "
      "in brackets the ratio to the reference's median):")
print()
print("| live view | cycles | misses | per 100k | p50 us | p99 us | p99.9 us | max us |")
print("| --- | --- | --- | --- | --- | --- | --- | --- |")
for case in cases:
    mine = [r for r in rows if r["case"] == case]
    cycles = sum(r["cycles"] for r in mine)
    misses = sum(r["misses"] for r in mine)
    cells = []
    for key in ("p50", "p99", "p999"):
        value = median(case, key)
        ratio = f" ({value / median('off', key):.2f})" if "off" in cases else ""
        cells.append(f"{value:.1f}{ratio}")
    print(f"| {mine[0]['label']} | {cycles} | {misses} | {misses * 1e5 / max(cycles, 1):.1f} | "
          f"{' | '.join(cells)} | {max(r['max'] for r in mine):.0f} |")
PY
fi
