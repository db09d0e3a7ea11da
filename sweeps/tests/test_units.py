"""The pieces without Ray: the TOML editor of written configurations, results files,
TOML values of `--set`, and a trial whose binary fails."""

from __future__ import annotations

import json
import os
import stat
import tomllib
from pathlib import Path

import pytest

from rsm_sweeps.common import read_results, toml_value, write_results
from rsm_sweeps.run import run_trial
from rsm_sweeps.tomledit import set_key, write_config

DOC = """# head
[a]
x = 1  # one
list = [
  1, 2, # a comment with ] in it
  3,
]
[a.b]
x = "s # not a comment ]"
"""


def test_set_key_replaces_inserts_and_appends() -> None:
    """A written key is replaced in place (a multi-line array whole; a key of the same name
    in another table untouched), a missing key goes to the top of its table, a missing
    table to the end; comments elsewhere stay."""
    text = set_key(DOC, "a.list", [4.0])
    text = set_key(text, "a.b.x", 'q"uote')
    text = set_key(text, "a.y", True)
    text = set_key(text, "c.z", 1e-5)
    parsed = tomllib.loads(text)
    assert parsed == {"a": {"x": 1, "list": [4.0], "y": True, "b": {"x": 'q"uote'}}, "c": {"z": 1e-5}}
    assert text.startswith("# head\n[a]\ny = true\nx = 1  # one\nlist = [4.0]\n[a.b]\n")


def test_toml_values_round_trip() -> None:
    """Every value `--set` and the written configuration use parses back to the same value
    (floats bit for bit), and non-finite numbers are refused."""
    values = [0.1, 1e-5, 312.5, 1e300, -0.0, 3, True, "a\\b\"c", [1.0, [2, 3]], 5e-324]
    for value in values:
        back = tomllib.loads(f"v = {toml_value(value)}")["v"]
        assert back == value and type(back) is type(value), value
        if isinstance(value, float):
            assert back.hex() == value.hex()
    with pytest.raises(Exception):
        toml_value(float("nan"))


def test_results_file_drops_a_torn_line_and_sorts(tmp_path: Path) -> None:
    """Reading keeps whole result lines as written and drops a torn one; writing sorts by
    index."""
    path = tmp_path / "r.jsonl"
    lines = [json.dumps({"id": f"t{i:05}", "index": i, "ok": True}) for i in (2, 0, 1)]
    path.write_text("\n".join(lines) + '\n{"id": "t00003", "ind')
    results = read_results(path)
    assert sorted(results) == ["t00000", "t00001", "t00002"]
    assert results["t00002"] == (2, lines[0])
    write_results(path, results.values())
    assert path.read_text().splitlines() == [lines[1], lines[2], lines[0]]


def test_write_config_makes_paths_absolute_elsewhere(tmp_path: Path) -> None:
    """A configuration written to another folder names the base's files by absolute path
    (written keys and defaulted ones, and a scenario path); the tuned keys are set."""
    base_dir = tmp_path / "cfg"
    base_dir.mkdir()
    base = base_dir / "base.toml"
    base.write_text('[machine]\ndata_file = "m.json"\n[run]\nscenario = "s/x.toml"\n')
    out = tmp_path / "elsewhere" / "out.toml"
    write_config(base, out, {"controller.nmpc.stage_weight_flux": 100.0}, "# tuned\n")
    parsed = tomllib.loads(out.read_text())
    assert parsed["machine"]["data_file"] == str(base_dir / "m.json")
    assert parsed["run"]["scenario"] == str(base_dir / "s/x.toml")
    assert parsed["run"]["scenarios_directory"] == str(base_dir / "scenarios")
    assert parsed["controller"]["model"]["flux_fit_file"] == str(base_dir / "greybox_fit.toml")
    assert parsed["recording"]["directory"] == str(tmp_path / "recordings")
    assert parsed["controller"]["nmpc"]["stage_weight_flux"] == 100.0
    # Beside the base: relative paths stay as written.
    beside = base_dir / "out.toml"
    write_config(base, beside, {}, "")
    assert tomllib.loads(beside.read_text())["machine"]["data_file"] == "m.json"


def test_a_crashing_trial_is_a_failed_result(tmp_path: Path) -> None:
    """A binary that dies without a result line gives a result with ok = false, the
    trial's id, index, seed and overrides, and the exit status and last stderr line."""
    fake = tmp_path / "rsm-hil"
    fake.write_text("#!/bin/sh\necho 'solver exploded' >&2\nexit 101\n")
    fake.chmod(fake.stat().st_mode | stat.S_IXUSR)
    trial = {"id": "t00007", "index": 7, "seed": 9, "overrides": {"a.b": 1}}
    index, line = run_trial(str(fake), str(tmp_path / "trials.jsonl"), trial, os.getcwd())
    result = json.loads(line)
    assert index == 7
    assert {k: result[k] for k in ("id", "index", "seed", "overrides", "ok", "metrics")} == {
        "id": "t00007", "index": 7, "seed": 9, "overrides": {"a.b": 1}, "ok": False, "metrics": None
    }
    assert "status 101" in result["error"] and "solver exploded" in result["error"]
