#!/usr/bin/env bash
# Lockstep benchmark of the HIL process set (issue 12): paper-157 with recording, the wall
# time of the plant's loop (`rsm-hil run --mode lockstep --json`: "loop_s") beside its
# baseline measured in the same round: the same closed loop in one process
# (`rsm-hil bench controller --json`: "loop_s", which is `rsm-hil simulate`'s loop), for each
# lockstep wait strategy (`run.wait.lockstep`) and placement. ROUNDS rounds (default 3) of
# every row, one after the other. Prints per run: the baseline's loop, the plant's loop, their
# ratio (goal <= 1.5), the real-time factor of the plant's loop (goal >= 15x), the lossless
# check (lost samples, plant waits for the recorder) and the load average.
#
#   scripts/bench-lockstep.sh
#   ROUNDS=5 ROWS="yield:shared_cpu event:none" scripts/bench-lockstep.sh
set -euo pipefail
cd "$(dirname "$0")/.."
rounds="${ROUNDS:-3}"
rows="${ROWS:-yield:shared_cpu futex:shared_cpu event:none event:shared_cpu}"
cargo build --release --quiet
bin="${CARGO_TARGET_DIR:-target}/release/rsm-hil"
scratch="$(mktemp -d)"
trap 'rm -rf "$scratch"' EXIT
echo "CPU: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ *//'), $(nproc) CPUs; paper-157 (2.25 s simulated), NMPC, recording on"
echo "| round | wait strategy | placement | simulate loop s (baseline) | plant loop s | ratio | x real time | lost samples | recorder holds | load avg |"
echo "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"
for round in $(seq "$rounds"); do
  for row in $rows; do
    strategy="${row%%:*}"
    placement="${row##*:}"
    config="$scratch/$strategy-$placement.toml"
    "$bin" config check config/default.toml |
      sed -e "s/^lockstep = .*/lockstep = \"$strategy\"/" \
          -e "s/^placement = .*/placement = \"$placement\"/" >"$config"
    load="$(cut -d' ' -f1 /proc/loadavg)"
    base="$("$bin" bench controller --config "$config" --json)"
    summary="$("$bin" run --config "$config" --mode lockstep --record "$scratch/run.mcap" \
      --json 2>"$scratch/stderr" | tail -n 1)" || {
      echo "run failed ($strategy, $placement):" >&2
      cat "$scratch/stderr" >&2
      exit 1
    }
    rm -f "$scratch/run.mcap"
    python3 - "$round" "$strategy" "$placement" "$load" "$base" "$summary" <<'PY'
import json, sys
round_, strategy, placement, load, base, summary = sys.argv[1:7]
b, s = json.loads(base), json.loads(summary)
simulated_s = s["cycles"] / s["rate_hz"]
print(f"| {round_} | {strategy} | {placement} | {b['loop_s']:.4f} | {s['loop_s']:.4f} | "
      f"{s['loop_s'] / b['loop_s']:.2f} | {simulated_s / s['loop_s']:.1f} | {s['lost_samples']} | "
      f"{s['recorder_holds']} | {load} |")
PY
  done
done
