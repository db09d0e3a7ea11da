"""Tune smoke test: a 6-trial Ray Tune + Optuna run on a short scenario writes a
configuration that `rsm-hil config check` accepts and that is no worse than the default."""

from __future__ import annotations

import json
import subprocess
import tomllib
from dataclasses import replace
from pathlib import Path

from conftest import DATA, REPO, home_files, rsm_sweeps

from rsm_sweeps.tune import evaluate, load_tune_file

TUNED = ("controller.nmpc.stage_weight_flux", "controller.nmpc.stage_weight_voltage")


def lookup(table: dict, dotted: str):
    for part in dotted.split("."):
        table = table[part]
    return table


def test_tune_writes_a_valid_configuration_no_worse_than_the_default(
    binary: str, ray_env: dict, tmp_path: Path
) -> None:
    """The tune runs 6 trials and writes, outside the base's folder, a configuration that
    `rsm-hil config check` accepts, whose tuned keys are the best feasible trial's values
    and whose other keys (paths made absolute) are the default's. Evaluated again from the
    written file, on the same scenario set, it is feasible and its mean RMS current error
    is at most the default configuration's; the trials file lists all 6 trials, each with
    its feasibility. Nothing is written into HOME."""
    spec = load_tune_file(DATA / "tune-smoke.toml")
    out = tmp_path / "tuned" / "best.toml"
    proc = rsm_sweeps(
        ["tune", str(DATA / "tune-smoke.toml"), "--out", str(out), "--num-cpus", "2",
         "--temp-dir", str(ray_env["temp"]), "--binary", binary],
        ray_env["env"],
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "6 trials" in proc.stdout, proc.stdout

    check = subprocess.run([binary, "config", "check", str(out)], capture_output=True, text=True)
    assert check.returncode == 0, check.stderr
    written = tomllib.loads(out.read_text())
    resolved = tomllib.loads(check.stdout)
    default = tomllib.loads(
        subprocess.run([binary, "config", "check", str(REPO / "config/default.toml")],
                       capture_output=True, text=True, check=True).stdout
    )
    for key in ("machine.data_file", "controller.model.flux_fit_file", "run.scenarios_directory"):
        assert lookup(resolved, key) == lookup(default, key), key
    for section in ("plant", "run", "recording"):
        assert resolved[section] == default[section], section

    trials = [json.loads(line) for line in out.with_name("best.toml.trials.jsonl").read_text().splitlines()]
    assert len(trials) == 6
    base_values = {k: lookup(default, k) for k in TUNED}
    assert [t["values"] for t in trials].count(base_values) == 1, "the base is one trial"
    feasible = [t for t in trials if t["feasible"]]
    best = min(feasible, key=lambda t: t["objective"])
    assert {k: lookup(written, k) for k in TUNED} == best["values"]
    # With this seed a sampled trial beats the paper's weights (the first trial): were the
    # best the base itself, the checks that the file carries the best values would be
    # vacuous.
    assert best["values"] != base_values, best

    budget_us = lookup(default, "run.deadline_budget_s") * 1e6
    base_score = evaluate(binary, spec, {}, budget_us)
    tuned_score = evaluate(binary, replace(spec, base=out), {}, budget_us)
    assert base_score["feasible"] and tuned_score["feasible"], (base_score, tuned_score)
    assert tuned_score["mean_metric"] == best["mean_metric"], "the file carries the best trial"
    assert tuned_score["mean_metric"] <= base_score["mean_metric"]
    # Four steps to at most 58 N m (36 A reference) in 40 ms segments: an RMS error above 0
    # and below the largest reference.
    assert 0.0 < tuned_score["mean_metric"] < 36.0
    assert home_files(ray_env["home"]) == [], "Ray or Tune wrote into HOME"


def test_tune_file_errors_name_the_key(ray_env: dict, tmp_path: Path) -> None:
    """A tune file with an unknown key, or a search space that is no distribution, exits 2
    naming the key, before Ray starts."""
    cases = {
        "num_sample = 3": "num_sample: unknown key",
        '[space]\n"controller.nmpc.stage_weight_flux" = { gaussian = [1, 2] }':
            "space.controller.nmpc.stage_weight_flux",
        '[space]\n"controller.nmpc.stage_weight_flux" = { loguniform = [0.0, 2.0] }':
            "loguniform: expected lo > 0",
    }
    # The tune file's base and scenario are relative to its folder: made absolute here.
    good = (DATA / "tune-smoke.toml").read_text()
    good = good.replace("../../../config/default.toml", str(REPO / "config/default.toml"))
    good = good.replace('"short-scenario.toml"', json.dumps(str(DATA / "short-scenario.toml")))
    head, _, _ = good.partition("[space]")
    for i, (change, message) in enumerate(cases.items()):
        bad = tmp_path / f"bad-{i}.toml"
        bad.write_text(head + change + "\n" if change.startswith("[space]") else change + "\n" + good)
        proc = rsm_sweeps(["tune", str(bad)], ray_env["env"])
        assert proc.returncode == 2, (change, proc.stdout, proc.stderr)
        assert message in proc.stderr, (change, proc.stderr)
