#!/usr/bin/env bash
# Soak test of the HIL process set (issue 15, point 1): MINUTES (default 10) of realtime
# runs of the default configuration at 4 kHz, back to back (SOAK_RUNS runs, default 2, of
# MINUTES*60/SOAK_RUNS seconds each). Every 10 s (and 2 s before a run ends) it samples, for the launcher and each of
# plant, controller and recorder: resident memory (VmRSS), open file descriptors
# (/proc/PID/fd), threads (/proc/PID/status) and the iceoryx2 shared-memory files it maps
# (/dev/shm/iox2_* in /proc/PID/maps); and for the run: its iceoryx2 files on disk (the
# service files of its run id in /tmp/iceoryx2/services, and the node directories and node
# monitor files of its processes in /tmp/iceoryx2/nodes).
#
# It passes when
# - nothing grows after the warm-up (the first minute of a run; a third of a run shorter
#   than 3 min): per process, the private resident memory (RssAnon: heap and stacks, where
#   a leak lands) stays within RSS_TOLERANCE_KB (default 128 kB) of its value at the end of
#   the warm-up, the recorder's within that plus RECORDER_INDEX_BYTES_PER_S (default 2048)
#   per second (the MCAP summary indexes every chunk it writes, a few hundred bytes per
#   chunk of 1 MiB, 3 to 4 chunks per second at 4 kHz, and must hold them until the file's
#   end), and, when the warm-up is shorter than a minute (the CI variant), another
#   RECORDER_FIRST_MINUTE_KB (default 256 kB: its compression and write buffers reach their
#   high-water mark within the first minute, up to +256 kB after 10 s in the 10 min figures);
#   descriptors, threads, mapped iceoryx2 files and the run's iceoryx2 files on disk
#   never exceed theirs. VmRSS and RssShmem are recorded, not judged: the shared pages of
#   the iceoryx2 segments count once touched and grow, up to the segments' fixed size, as
#   the sample slots cycle;
# - no recorded sample is lost: the run's `lost_samples` is 0, its cycle count is the
#   planned one and equals the recording's (`rsm-hil report --json`), and the recording
#   misses no sequence number except the actuations (and controller states) of the
#   measurements the controller left unanswered, exactly `unanswered_measurements` of each;
# - every deadline miss is counted: `deadline_misses` of the run equals the cycles flagged
#   DEADLINE_MISSED in the recording;
# - every run succeeds, and after each run (and after the last) its iceoryx2 files are gone,
#   and no /dev/shm/iox2_* or /tmp/iceoryx2 file created during the soak is left that no
#   live process holds (another user's run on a shared host holds its own).
#
# Why 128 kB: at 4 kHz a leak of 1 byte per cycle is 240 kB per minute, 960 kB in the 4
# minutes after the warm-up of a 5 min run of the 10 min soak (alone more than the
# recorder's whole allowance there, 128 + 480 kB), and 216 kB in the 18 s after the warm-up
# of a 30 s run of the 60 s CI variant for 3 B per cycle (more than 128 kB; for the
# recorder, still in its first minute there, 6 B per cycle exceed 128 + 36 + 256 kB). A run that does
# not leak moves in steps of at most ~100 kB (a deeper stack or a rare path touched once;
# the 10 min figures in the README), never steadily.
#
# The miss policy is not under test here (issue 15 point 2 is): the runs raise
# run.max_consecutive_misses to 1000000, so a host stall on a shared machine is counted,
# not fatal.
#
#   scripts/soak.sh          # 10 minutes
#   scripts/soak.sh 1        # the CI variant (tests/soak.rs)
#
# Needs target/release/{rsm-hil,plant,controller,recorder} (cargo build --release --bin
# rsm-hil --bin plant --bin controller --bin recorder); RSM_HIL_BIN overrides the launcher.
# Samples go to $SOAK_OUT/samples.tsv (default a temporary directory, kept on failure);
# recordings are deleted once checked unless SOAK_KEEP=1. Exit status 0 = pass, 1 = fail,
# 2 = usage or setup error.
set -uo pipefail

minutes="${1:-10}"
if ! [[ "$minutes" =~ ^[0-9]+$ ]] || [ "$minutes" -lt 1 ]; then
  echo "usage: scripts/soak.sh [MINUTES]  (a whole number >= 1)" >&2
  exit 2
fi
root="$(cd "$(dirname "$0")/.." && pwd)"
bin="${RSM_HIL_BIN:-$root/target/release/rsm-hil}"
runs="${SOAK_RUNS:-2}"
rss_tolerance_kb="${RSS_TOLERANCE_KB:-128}"
recorder_index_bytes_per_s="${RECORDER_INDEX_BYTES_PER_S:-2048}"
recorder_first_minute_kb="${RECORDER_FIRST_MINUTE_KB:-256}"
interval_s=10
for b in "$bin" "$(dirname "$bin")"/{plant,controller,recorder}; do
  if [ ! -x "$b" ]; then
    echo "soak: $b is missing: cargo build --release --bin rsm-hil --bin plant --bin controller --bin recorder" >&2
    exit 2
  fi
done
out="${SOAK_OUT:-$(mktemp -d /tmp/rsm-soak.XXXXXX)}"
mkdir -p "$out"
run_s=$((minutes * 60 / runs))
if [ "$run_s" -ge 180 ]; then warmup_s=60; else warmup_s=$((run_s / 3)); fi
samples="$out/samples.tsv"
failures=0
fail() {
  echo "soak: FAIL: $*" >&2
  failures=$((failures + 1))
}

# The configuration: the default one, resolved, with misses counted rather than fatal.
config="$out/soak.toml"
if ! "$bin" config check "$root/config/default.toml" |
  sed -e "s/^max_consecutive_misses = .*/max_consecutive_misses = 1000000/" >"$config"; then
  echo "soak: cannot resolve config/default.toml" >&2
  exit 2
fi
grep -q '^max_consecutive_misses = 1000000$' "$config" || {
  echo "soak: run.max_consecutive_misses not found in the resolved configuration" >&2
  exit 2
}

# iceoryx2 files on the host (for the final check): /dev/shm/iox2_* and /tmp/iceoryx2.
iox_files() {
  {
    find /dev/shm -maxdepth 1 -name 'iox2_*' ! -name '*.global_mgmt' 2>/dev/null
    find /tmp/iceoryx2 -mindepth 1 ! -type d 2>/dev/null
  } | sort
}
# The iceoryx2 files of run $1 whose processes are $2..: its service files and its
# processes' node directories (every file inside) and node monitor files.
run_iox_files() {
  local run_id="$1"
  shift
  local n=0 f d id pid
  for f in /tmp/iceoryx2/services/*.service; do
    [ -e "$f" ] || continue
    grep -q "^service_name = \"rsm-hil/$run_id/" "$f" 2>/dev/null && n=$((n + 1))
  done
  for d in /tmp/iceoryx2/nodes/*/; do
    [ -e "$d/iox2_node.details" ] || continue
    for pid in "$@"; do
      if grep -qx "process = $pid" "$d/iox2_node.details" 2>/dev/null; then
        id="$(basename "$d")"
        n=$((n + $(find "$d" -type f 2>/dev/null | wc -l)))
        n=$((n + $(find /tmp/iceoryx2/nodes -maxdepth 1 -name "iox2_$id.*" 2>/dev/null | wc -l)))
      fi
    done
  done
  echo "$n"
}
# One sample of process $3 (named $2) of run $1 at $4 s: a line of samples.tsv.
sample_process() {
  local run="$1" name="$2" pid="$3" t="$4" rss anon shmem threads fds maps
  rss="$(awk '/^VmRSS:/ {print $2}' "/proc/$pid/status" 2>/dev/null)"
  anon="$(awk '/^RssAnon:/ {print $2}' "/proc/$pid/status" 2>/dev/null)"
  shmem="$(awk '/^RssShmem:/ {print $2}' "/proc/$pid/status" 2>/dev/null)"
  threads="$(awk '/^Threads:/ {print $2}' "/proc/$pid/status" 2>/dev/null)"
  fds="$(ls "/proc/$pid/fd" 2>/dev/null | wc -l)"
  maps="$(grep -o '/dev/shm/iox2_[^ ]*' "/proc/$pid/maps" 2>/dev/null | sort -u | wc -l)"
  # A process that ended between the listing and the reads gives no sample.
  [ -n "$rss" ] && [ -n "$anon" ] && [ -n "$threads" ] || return 0
  printf '%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\n' "$run" "$t" "$name" "$pid" "$rss" "$fds" "$threads" "$maps" "$anon" "$shmem" >>"$samples"
}
json_number() { # json_number KEY FILE: the first numeric value of "KEY" in FILE
  grep -o "\"$1\": *[0-9]*" "$2" | head -n 1 | grep -o '[0-9]*$'
}

iox_before="$out/iox-before.txt"
iox_files >"$iox_before"
printf 'run\tt_s\tprocess\tpid\trss_kb\tfds\tthreads\tiox2_maps\tanon_kb\tshmem_kb\n' >"$samples"
echo "soak: $runs runs of $run_s s at run.rate_hz (warm-up $warmup_s s), samples every $interval_s s, in $out"

for run in $(seq 1 "$runs"); do
  rec="$out/run-$run.mcap"
  json="$out/run-$run.json"
  "$bin" run --config "$config" --mode realtime --duration "$run_s" --record "$rec" --json \
    >"$json" 2>"$out/run-$run.stderr" &
  launcher=$!
  # The children: plant, controller, recorder (they start within a few seconds).
  declare -A pids=()
  for _ in $(seq 1 100); do
    # Children, or grandchildren when RSM_HIL_BIN is a wrapper script.
    for child in $(pgrep -P "$launcher" 2>/dev/null) $(pgrep -P "$(pgrep -P "$launcher" 2>/dev/null | paste -sd, -)" 2>/dev/null); do
      name="$(cat "/proc/$child/comm" 2>/dev/null)"
      case "$name" in plant | controller | recorder) pids[$name]=$child ;; esac
    done
    [ "${#pids[@]}" -eq 3 ] && break
    sleep 0.1
  done
  if [ "${#pids[@]}" -ne 3 ]; then
    fail "run $run: found ${#pids[@]} of plant, controller, recorder under launcher $launcher"
  fi
  run_id="$(tr '\0' ' ' <"/proc/${pids[plant]:-0}/cmdline" 2>/dev/null | grep -o -- '--run-id [^ ]*' | cut -d' ' -f2)"
  start=$SECONDS
  next=$interval_s
  last_done=0
  while kill -0 "$launcher" 2>/dev/null; do
    sleep 0.2
    t=$((SECONDS - start))
    # Every 10 s, and once more 2 s before the end (the last steady-state instant; the last
    # second of a run is its shutdown).
    if [ "$t" -ge "$next" ] && [ "$t" -le $((run_s - 2)) ]; then
      next=$((next + interval_s))
    elif [ "$t" -ge $((run_s - 2)) ] && [ "$last_done" = 0 ]; then
      last_done=1
    else
      continue
    fi
    sample_process "$run" launcher "$launcher" "$t"
    for name in plant controller recorder; do
      [ -n "${pids[$name]:-}" ] && sample_process "$run" "$name" "${pids[$name]}" "$t"
    done
    printf '%s\t%s\trun\t-\t-\t-\t-\t%s\t-\t-\n' "$run" "$t" "$(run_iox_files "$run_id" "${pids[@]}")" >>"$samples"
  done
  wait "$launcher"
  status=$?
  [ "$status" -eq 0 ] || fail "run $run: rsm-hil run exited with $status: $(tail -n 3 "$out/run-$run.stderr")"

  # Growth after the warm-up, per process (and for the run's iceoryx2 files): the worst
  # sample of each measure, once.
  awk -F'\t' -v run="$run" -v warm="$warmup_s" -v tol="$rss_tolerance_kb" -v idx="$recorder_index_bytes_per_s" -v early="$recorder_first_minute_kb" '
    function report(key, what, text) { if (!((key, what) in said)) { said[key, what] = 1; printf "run %s: %s %s\n", run, key, text } }
    $1 == run && $2 >= warm {
      key = $3
      if (!(key in base_t)) { base_t[key] = $2; anon[key] = $9; fds[key] = $6; thr[key] = $7; maps[key] = $8; next }
      seen[key]++
      if ($3 != "run") {
        allowed = tol + (key == "recorder" ? ($2 - base_t[key]) * idx / 1024 + (warm < 60 ? early : 0) : 0)
        if ($9 - anon[key] > allowed && $9 - anon[key] > worst[key]) {
          worst[key] = $9 - anon[key]
          text[key] = sprintf("RssAnon %s kB at %s s, %s kB at %s s: +%s kB > %.0f kB allowed", $9, $2, anon[key], base_t[key], $9 - anon[key], allowed)
        }
        if ($6 > fds[key]) report(key, "fds", sprintf("open files %s at %s s > %s at %s s", $6, $2, fds[key], base_t[key]))
        if ($7 > thr[key]) report(key, "threads", sprintf("threads %s at %s s > %s at %s s", $7, $2, thr[key], base_t[key]))
      }
      if ($8 > maps[key]) report(key, "iox", sprintf("iceoryx2 files %s at %s s > %s at %s s", $8, $2, maps[key], base_t[key]))
    }
    END {
      for (k in worst) printf "run %s: %s %s\n", run, k, text[k]
      for (k in base_t) if (!(k in seen)) printf "run %s: %s has no sample after the warm-up one\n", run, k
      if (length(base_t) == 0) printf "run %s: no sample after the warm-up\n", run
    }' "$samples" >"$out/growth-$run.txt"
  while IFS= read -r line; do fail "$line"; done <"$out/growth-$run.txt"

  # The run's counters against its recording.
  cycles="$(json_number cycles "$json")"
  misses="$(json_number deadline_misses "$json")"
  lost="$(json_number lost_samples "$json")"
  unanswered="$(json_number unanswered_measurements "$json")"
  rate="$(grep -o '"rate_hz": *[0-9.]*' "$json" | grep -o '[0-9.]*$')"
  planned="$(awk -v d="$run_s" -v r="$rate" 'BEGIN { n = d * r; printf "%d", (n == int(n)) ? n : int(n) + 1 }')"
  [ "$lost" = 0 ] || fail "run $run: lost_samples = ${lost:-missing}"
  [ "$cycles" = "$planned" ] || fail "run $run: cycles = ${cycles:-missing}, planned $planned"
  report="$out/report-$run.json"
  if "$bin" report --json "$rec" --out "$out/report-$run" >"$report" 2>/dev/null; then
    rec_cycles="$(json_number cycles "$report")"
    rec_misses="$(json_number deadline_misses "$report")"
    [ "$rec_cycles" = "$cycles" ] || fail "run $run: the recording has ${rec_cycles:-no} cycles, the run reports $cycles"
    [ "$rec_misses" = "$misses" ] || fail "run $run: the recording flags ${rec_misses:-no} deadline misses, the run counted $misses"
    while IFS= read -r warning; do
      stream="$(sed -n 's/.*: stream \([a-z_]*\): \([0-9]*\) sequence numbers missing.*/\1/p' <<<"$warning")"
      count="$(sed -n 's/.*: stream \([a-z_]*\): \([0-9]*\) sequence numbers missing.*/\2/p' <<<"$warning")"
      case "$stream" in
        actuation | controller_state) [ "$count" = "$unanswered" ] ||
          fail "run $run: $stream misses $count sequence numbers, the controller left $unanswered measurements unanswered" ;;
        *) fail "run $run: recording warning: $warning" ;;
      esac
    done < <(grep -o '"recording [^"]*"' "$report" | tr -d '"')
  else
    fail "run $run: rsm-hil report cannot read $rec"
  fi
  echo "soak: run $run ($run_id): cycles $cycles, deadline misses $misses (recording: ${rec_misses:-?}), lost $lost, unanswered $unanswered"

  # The run's iceoryx2 files are gone once it has ended.
  left="$(run_iox_files "$run_id" "${pids[@]}")"
  [ "$left" = 0 ] || fail "run $run: $left iceoryx2 files of run $run_id are left after it ended"
  for name in "${!pids[@]}"; do
    if kill -0 "${pids[$name]}" 2>/dev/null && grep -q "$run_id" "/proc/${pids[$name]}/cmdline" 2>/dev/null; then
      fail "run $run: $name (pid ${pids[$name]}) is still running"
    fi
  done
  [ "${SOAK_KEEP:-0}" = 1 ] || rm -rf "$rec" "$out/report-$run"
  unset pids
done

# Nothing the soak created is left unless a live process holds it.
iox_files >"$out/iox-after.txt"
held="$(cat /proc/[0-9]*/maps 2>/dev/null | grep -o '/dev/shm/iox2_[^ ]*' | sort -u)"
while IFS= read -r f; do
  [ -n "$f" ] || continue
  if grep -qxF "$f" <<<"$held"; then continue; fi
  if [ -S "$f" ] || [[ "$f" == /tmp/iceoryx2/* ]]; then
    # A socket or node/service file of another run that is still alive is in use.
    if find /proc/[0-9]*/fd -lname "$f" 2>/dev/null | grep -q .; then continue; fi
    case "$f" in
      /tmp/iceoryx2/services/*) grep -q '^service_name = "rsm-hil/' "$f" 2>/dev/null || continue ;;
    esac
    node_pid="$(sed -n 's/^process = //p' "$(dirname "$f")/iox2_node.details" 2>/dev/null)"
    if [ -n "$node_pid" ] && kill -0 "$node_pid" 2>/dev/null; then continue; fi
    if [[ "$f" == /tmp/iceoryx2/services/* ]]; then
      run_of="$(sed -n 's/^service_name = "rsm-hil\/\([^/]*\)\/.*/\1/p' "$f")"
      # Run ids start with the launcher's pid.
      if [ -n "$run_of" ] && kill -0 "${run_of%%-*}" 2>/dev/null; then continue; fi
    fi
  fi
  fail "iceoryx2 file left after the soak: $f"
done < <(comm -13 "$iox_before" "$out/iox-after.txt")

# Figures: per run and process, the warm-up sample -> the last one, and the maximum.
echo "soak: per run and process after the warm-up (first -> last sample, max):"
awk -F'\t' -v warm="$warmup_s" '
  NR > 1 && $2 >= warm && $3 != "run" {
    k = sprintf("run %s %-10s", $1, $3)
    if (!(k in first)) { order[++n] = k; first[k] = $5; fa[k] = $9; fs[k] = $10; ffd[k] = $6; fth[k] = $7; fmp[k] = $8; ft[k] = $2 }
    last[k] = $5; la[k] = $9; ls[k] = $10; lfd[k] = $6; lth[k] = $7; lmp[k] = $8; lt[k] = $2
    if ($5 > mx[k]) mx[k] = $5
    if ($9 > ma[k]) ma[k] = $9
  }
  END {
    for (i = 1; i <= n; i++) {
      k = order[i]
      printf "  %s %3d..%3d s: VmRSS %d -> %d kB (max %d), RssAnon %d -> %d kB (max %d), RssShmem %d -> %d kB, fds %d -> %d, threads %d -> %d, iceoryx2 maps %d -> %d\n",
        k, ft[k], lt[k], first[k], last[k], mx[k], fa[k], la[k], ma[k], fs[k], ls[k], ffd[k], lfd[k], fth[k], lth[k], fmp[k], lmp[k]
    }
  }' "$samples"
if [ "$failures" -eq 0 ]; then
  echo "soak: PASS ($minutes min, $runs runs; samples in $samples)"
  [ -n "${SOAK_OUT:-}" ] || [ "${SOAK_KEEP:-0}" = 1 ] || rm -rf "$out"
  exit 0
fi
echo "soak: FAIL: $failures problems (samples in $samples)" >&2
exit 1
