"""Ray smoke test: a campaign on a local Ray cluster (2 CPUs, no dashboard) gives the
results of `rsm-hil sweep run --jobs 1`, resumes, and leaves nothing in the home folder."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

from conftest import DATA, home_files, rsm_sweeps

#: Result fields that are measurements of time, not of the simulation: the wall time of the
#: trial and the controller's compute-time percentiles (`metrics.compute_us`).
TIMING = ("wall_s",)
TIMING_METRICS = ("compute_us",)


def deterministic(line: str) -> dict:
    """A result line without its timing fields."""
    result = json.loads(line)
    for key in TIMING:
        result.pop(key)
    if result.get("metrics") is not None:
        for key in TIMING_METRICS:
            result["metrics"].pop(key)
    return result


def plan(binary: str, tmp: Path) -> tuple[Path, list[dict]]:
    trials = tmp / "trials.jsonl"
    proc = subprocess.run(
        [binary, "sweep", "plan", str(DATA / "smoke-sweep.toml"), "--out", str(trials)],
        capture_output=True, text=True,
    )
    assert proc.returncode == 0, proc.stderr
    listed = [json.loads(line) for line in trials.read_text().splitlines()]
    assert len(listed) == 8, "2 controllers x 2 voltages x 2 samples"
    return trials, listed


def test_ray_campaign_equals_sweep_run_and_resumes(binary: str, ray_env: dict, tmp_path: Path) -> None:
    """The Ray results file has one line per trial, every id of the trial list in index
    order, and every field but the timing ones equal (floats bit for bit: the JSON numbers
    are the shortest round-trip form, so equal text parses to equal bits and vice versa) to
    the file `rsm-hil sweep run --jobs 1` writes. Every trial ran (ok) with a current error
    in a physical range. After losing the last trials (and a torn line) the campaign
    resumes, runs only those (2 trials a task: the chunked path), and ends with the same
    file. Ray wrote nothing to HOME, and
    its session folder is the one given."""
    trials, listed = plan(binary, tmp_path)
    reference = tmp_path / "reference.jsonl"
    proc = subprocess.run(
        [binary, "sweep", "run", str(trials), "--jobs", "1", "--out", str(reference)],
        capture_output=True, text=True,
    )
    assert proc.returncode == 0, proc.stderr
    expected = [deterministic(line) for line in reference.read_text().splitlines()]

    out = tmp_path / "ray.jsonl"
    args = ["run", str(trials), "--address", "local", "--num-cpus", "2",
            "--temp-dir", str(ray_env["temp"]), "--out", str(out), "--binary", binary]
    proc = rsm_sweeps(args, ray_env["env"])
    assert proc.returncode == 0, proc.stderr
    assert "8 ran (0 failed), 0 already" in proc.stdout, proc.stdout
    lines = out.read_text().splitlines()
    assert [json.loads(line)["id"] for line in lines] == [t["id"] for t in listed]
    assert [json.loads(line)["index"] for line in lines] == list(range(8))
    got = [deterministic(line) for line in lines]
    assert got == expected
    for result in got:
        assert result["ok"], result
        # Torque steps up to 58 N m (about 36 A of current reference) over 20 ms segments:
        # an RMS current error above 0 and below the largest reference step.
        assert 0.0 < result["metrics"]["rms_current_error_a"] < 40.0, result
    # The overrides took effect: the 4 NMPC trials (2 voltages x 2 draws of the model's
    # R_s) differ from each other; the PI does not use the NMPC model's R_s, so its 4
    # trials are 2 pairs (one per voltage), none equal to an NMPC trial.
    rms = {c: [r["metrics"]["rms_current_error_a"] for r in got if r["metrics"]["controller"] == c]
           for c in ("nmpc", "pi")}
    assert len(set(rms["nmpc"])) == 4 and len(set(rms["pi"])) == 2, rms
    assert not set(rms["nmpc"]) & set(rms["pi"]), rms

    # Interrupted: the last three results lost, a torn line at the end. Resumed with 2
    # trials a task (one rsm-hil process for trials 5 and 6, `--index` for trial 7; the
    # first run had one trial a task, the default for 8 trials on 2 CPUs).
    out.write_text("\n".join(lines[:5]) + "\n" + lines[5][:40])
    proc = rsm_sweeps(args + ["--chunk", "2"], ray_env["env"])
    assert proc.returncode == 0, proc.stderr
    assert "3 ran (0 failed), 5 already" in proc.stdout, proc.stdout
    resumed = out.read_text().splitlines()
    assert resumed[:5] == lines[:5], "kept results are kept as written"
    assert [deterministic(line) for line in resumed] == expected

    assert home_files(ray_env["home"]) == [], "Ray wrote into HOME"
    sessions = list(Path(ray_env["temp"]).glob("session_*"))
    assert sessions, "the Ray session folder is not the one given"
