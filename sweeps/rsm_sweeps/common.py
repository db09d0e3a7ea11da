"""What `run` and `tune` share: finding the `rsm-hil` binary, trial lists, results files,
and TOML values for `--set`."""

from __future__ import annotations

import json
import math
import os
import shutil
import sys
from pathlib import Path
from typing import Any, Iterable

#: Environment variable naming the `rsm-hil` binary (used when `--binary` is not given).
BINARY_ENV = "RSM_HIL"


class SweepError(Exception):
    """A user error (bad file, missing binary): printed without a traceback, exit 2."""


def find_binary(given: str | None) -> str:
    """The `rsm-hil` binary as an absolute path: `given` (`--binary`), else `$RSM_HIL`,
    else `rsm-hil` on PATH, else this repository's `target/release/rsm-hil`."""
    candidates: list[str] = []
    if given:
        candidates.append(given)
    elif os.environ.get(BINARY_ENV):
        candidates.append(os.environ[BINARY_ENV])
    else:
        on_path = shutil.which("rsm-hil")
        if on_path:
            candidates.append(on_path)
        candidates.append(str(Path(__file__).resolve().parents[2] / "target/release/rsm-hil"))
    for candidate in candidates:
        path = Path(candidate)
        if path.is_file() and os.access(path, os.X_OK):
            return str(path.resolve())
    raise SweepError(
        f"no rsm-hil binary (tried {', '.join(candidates)}): build it with "
        "`cargo build --release --bin rsm-hil` or pass --binary PATH"
    )


def read_trials(path: Path) -> list[dict[str, Any]]:
    """The trials of a trial list (`rsm-hil sweep plan`): one JSON object a line with at
    least `id` (string) and `index` (integer), in file order. Blank lines are skipped."""
    trials: list[dict[str, Any]] = []
    try:
        text = path.read_text()
    except OSError as err:
        raise SweepError(f"{path}: {err.strerror or err}") from err
    seen: set[str] = set()
    for number, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        try:
            trial = json.loads(line)
        except json.JSONDecodeError as err:
            raise SweepError(f"{path}:{number}: not JSON: {err.msg}") from err
        if (
            not isinstance(trial, dict)
            or not isinstance(trial.get("id"), str)
            or not isinstance(trial.get("index"), int)
            or isinstance(trial.get("index"), bool)
        ):
            raise SweepError(f"{path}:{number}: a trial needs a string `id` and an integer `index`")
        if trial["id"] in seen:
            raise SweepError(f"{path}:{number}: trial id {trial['id']!r} repeated")
        seen.add(trial["id"])
        trials.append(trial)
    return trials


def read_results(path: Path) -> dict[str, tuple[int, str]]:
    """The results already in a results file, by trial id: (index, the line as written).
    A missing file has none; a line that does not parse (the torn last line of an
    interrupted run) is dropped, so that trial runs again."""
    results: dict[str, tuple[int, str]] = {}
    try:
        text = path.read_text()
    except FileNotFoundError:
        return results
    except OSError as err:
        raise SweepError(f"{path}: {err.strerror or err}") from err
    for line in text.splitlines():
        try:
            result = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(result, dict) and isinstance(result.get("id"), str) and isinstance(
            result.get("index"), int
        ):
            results[result["id"]] = (result["index"], line)
    return results


def write_results(path: Path, results: Iterable[tuple[int, str]]) -> None:
    """Writes results lines sorted by trial index (then by line, for a total order),
    atomically: a temporary file beside `path`, then renamed over it."""
    ordered = sorted(results)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w") as out:
        for _, line in ordered:
            out.write(line)
            out.write("\n")
    os.replace(tmp, path)


def toml_value(value: Any) -> str:
    """`value` in TOML syntax (for `--set KEY=VALUE` and for written configurations)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise SweepError(f"{value} is not a finite number")
        # The shortest round-trip form, always with a point or an exponent ("1.0", "1e-05"):
        # valid TOML, and it parses back to the same bits.
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    raise SweepError(f"{value!r}: no TOML form for a {type(value).__name__}")


def progress(done: int, total: int, started: float, now: float) -> None:
    """One progress line on stderr, rewritten in place; only on a terminal."""
    if not sys.stderr.isatty():
        return
    elapsed = now - started
    eta = elapsed / done * (total - done) if done else float("nan")
    eta_text = f"{eta:.0f} s" if math.isfinite(eta) else "?"
    end = "\n" if done == total else ""
    sys.stderr.write(f"\r{done}/{total} trials, {elapsed:.0f} s, ETA {eta_text}   {end}")
    sys.stderr.flush()
