"""`python -m rsm_sweeps run`: the trials of a trial list as Ray tasks.

Each trial is run by a task with one CPU: `rsm-hil sweep run TRIALS --index I --out -`,
which prints the trial's one result line. With `--chunk K` (K > 1) a task runs K
consecutive trials in one process instead (`rsm-hil sweep run CHUNK --jobs 1 --out -` on
a file of those K trial lines), which loads the configuration and the machine data once
for K trials: a process per trial costs about 10 ms of a 0.1 s paper-157 trial (README,
"Campaigns"). The default chunk is at most 32 trials and small enough for 4 tasks per CPU,
so a short campaign still spreads over every CPU (8 trials on 2 CPUs: one trial a task).
The result lines are the same either way.

The driver appends each line to the results file as it arrives (an interruption loses no
finished task) and, at the end, rewrites the file sorted by index: the file
`rsm-hil sweep run TRIALS --jobs N --out RESULTS` writes. Trials whose id is already in the
results file are not run again (resume).

The binary, the trial list and everything the trials name (configuration, scenario files)
must be at the same paths on every node of a cluster (a shared file system or a container
image): the tasks get paths, not files.
"""

from __future__ import annotations

import json
import os
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

from .cluster import ray_cluster
from .common import find_binary, progress, read_results, read_trials, write_results


def run_trial(binary: str, trials: str, trial: dict[str, Any], cwd: str) -> tuple[int, str]:
    """Runs one trial with `rsm-hil sweep run --index` and returns (index, its result line).

    A run that prints no result line (the binary crashed, was killed, or rejected its
    arguments) becomes a result with `ok = false` and the exit status and the end of its
    stderr as the error, so one bad trial never ends the campaign."""
    index = trial["index"]
    started = time.monotonic()
    try:
        proc = subprocess.run(
            [binary, "sweep", "run", trials, "--index", str(index), "--out", "-"],
            cwd=cwd if os.path.isdir(cwd) else None,
            capture_output=True,
            text=True,
            check=False,
        )
        lines = [line for line in proc.stdout.splitlines() if line.strip()]
        if len(lines) == 1:
            try:
                result = json.loads(lines[0])
            except json.JSONDecodeError:
                result = None
            if isinstance(result, dict) and result.get("id") == trial["id"]:
                return index, lines[0]
        stderr = proc.stderr.strip().splitlines()
        error = (
            f"rsm-hil sweep run --index {index} exited with status {proc.returncode}"
            f" and {len(lines)} output lines" + (f": {stderr[-1]}" if stderr else "")
        )
    except OSError as err:
        error = f"cannot run {binary}: {err}"
    failed = {
        "id": trial["id"],
        "index": index,
        "seed": trial.get("seed"),
        "overrides": trial.get("overrides", {}),
        "ok": False,
        "error": error,
        "metrics": None,
        "wall_s": time.monotonic() - started,
    }
    return index, json.dumps(failed, separators=(",", ":"))


def run_chunk(
    binary: str, trials: str, chunk: list[dict[str, Any]], cwd: str
) -> list[tuple[int, str]]:
    """Runs the trials `chunk` (consecutive ones of the list `trials`) and returns (index,
    result line) for each: one trial through `--index`, several in one process through a
    trial file of their own (in the worker's temporary folder; a relative `config` made
    absolute against the list's folder, where it resolves). A trial of the chunk without
    a result line (the process died) is run again on its own through `--index`, so it gets
    its result or its error."""
    if len(chunk) == 1:
        return [run_trial(binary, trials, chunk[0], cwd)]
    base_dir = os.path.dirname(trials)
    lines = []
    for trial in chunk:
        trial = dict(trial)
        if isinstance(trial.get("config"), str) and not os.path.isabs(trial["config"]):
            trial["config"] = os.path.normpath(os.path.join(base_dir, trial["config"]))
        lines.append(json.dumps(trial, separators=(",", ":")))
    by_id: dict[str, str] = {}
    with tempfile.TemporaryDirectory(prefix="rsm-chunk-") as scratch:
        path = os.path.join(scratch, "trials.jsonl")
        with open(path, "w") as f:
            f.write("\n".join(lines) + "\n")
        try:
            proc = subprocess.run(
                [binary, "sweep", "run", path, "--jobs", "1", "--out", "-"],
                cwd=cwd if os.path.isdir(cwd) else None,
                capture_output=True, text=True, check=False,
            )
            stdout = proc.stdout
        except OSError:
            stdout = ""
    for line in stdout.splitlines():
        try:
            result = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(result, dict) and isinstance(result.get("id"), str):
            by_id[result["id"]] = line
    return [
        (t["index"], by_id[t["id"]]) if t["id"] in by_id else run_trial(binary, trials, t, cwd)
        for t in chunk
    ]


def default_chunk(trials: int, cpus: int) -> int:
    """At most 32 trials a task, and at least 4 tasks per CPU while there are trials.

    Each task starts one `rsm-hil sweep run` process (about 10 ms: process start, the
    configuration and the machine data) and costs Ray about 6 ms of dispatch; measured on
    432 paper-157 trials on 2 CPUs, the trial phase took 10.2 % longer than `sweep run
    --jobs 2` with chunks of 8, 9.2 % with 27 and 7.1 % with 54.
    """
    return max(1, min(32, trials // (4 * max(1, cpus))))


def run_campaign(
    trials_path: Path,
    out: Path,
    address: str = "local",
    binary: str | None = None,
    num_cpus: int | None = None,
    temp_dir: str | None = None,
    chunk: int | None = None,
) -> dict[str, int]:
    """Runs every trial of `trials_path` not yet in `out` on Ray and writes `out` sorted
    by index, `chunk` trials a task (default [`default_chunk`] of the cluster's CPUs).
    Returns counts: `trials`, `skipped` (already there), `ran`, `failed`, and the
    seconds `start_s` (connecting to / starting the cluster) and `run_s` (first task
    submitted to last result in)."""
    import ray

    binary_path = find_binary(binary)
    trials = read_trials(trials_path)
    trials_abs = str(trials_path.resolve())
    existing = read_results(out)
    todo = [t for t in trials if t["id"] not in existing]
    counts: dict[str, Any] = {"trials": len(trials), "skipped": len(trials) - len(todo),
                              "ran": 0, "failed": 0, "start_s": 0.0, "run_s": 0.0}
    results = dict(existing)
    if todo:
        out.parent.mkdir(parents=True, exist_ok=True)
        # The results so far, whole lines only (a torn last line is dropped), then appended to.
        write_results(out, results.values())
        connecting = time.monotonic()
        with ray_cluster(address, num_cpus=num_cpus, temp_dir=temp_dir):
            cpus = int(ray.cluster_resources().get("CPU", 1))
            size = chunk if chunk and chunk > 0 else default_chunk(len(todo), cpus)
            task = ray.remote(num_cpus=1)(run_chunk)
            cwd = os.getcwd()
            started = time.monotonic()
            counts["start_s"] = started - connecting
            pending = {
                task.remote(binary_path, trials_abs, todo[i:i + size], cwd): None
                for i in range(0, len(todo), size)
            }
            progress(0, len(todo), started, started)
            with open(out, "a") as log:
                while pending:
                    ready, rest = ray.wait(list(pending), num_returns=1)
                    if rest:  # and whatever else is done by now, in one go
                        more, _ = ray.wait(rest, num_returns=len(rest), timeout=0)
                        ready += more
                    for ref in ready:
                        del pending[ref]
                        for index, line in ray.get(ref):
                            result = json.loads(line)
                            results[result["id"]] = (index, line)
                            log.write(line + "\n")
                            counts["ran"] += 1
                            if not result.get("ok", False):
                                counts["failed"] += 1
                        log.flush()
                    progress(counts["ran"], len(todo), started, time.monotonic())
            counts["run_s"] = time.monotonic() - started
    write_results(out, results.values())
    return counts
