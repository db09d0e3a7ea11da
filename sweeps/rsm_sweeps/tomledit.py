"""Writing a configuration: the base file's text (its comments kept) with some keys
replaced, and its relative paths made absolute when the copy lives in another folder."""

from __future__ import annotations

import os
import re
import tomllib
from pathlib import Path
from typing import Any

from .common import SweepError, toml_value

#: The configuration's path keys and their defaults (config/default.toml); relative ones
#: resolve against the configuration file's folder. `run.scenario` is a path only when it
#: contains "/" or ends in ".toml", otherwise a name in `run.scenarios_directory`.
PATH_KEYS: dict[str, str] = {
    "machine.data_file": "rsm_fem.json",
    "controller.model.flux_fit_file": "greybox_fit.toml",
    "run.scenarios_directory": "scenarios",
    "recording.directory": "../recordings",
}

_HEADER = re.compile(r"^\s*\[([^\[\]]+)\]\s*(#.*)?$")


def _lookup(table: dict[str, Any], dotted: str) -> Any:
    node: Any = table
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return node


def _value_end(lines: list[str], start: int) -> int:
    """The index after the last line of the value that starts on line `start` (an array
    may span lines: count brackets outside strings and comments)."""
    depth = 0
    for i in range(start, len(lines)):
        line = lines[i]
        j = line.index("=") + 1 if i == start else 0
        quote = ""
        while j < len(line):
            c = line[j]
            if quote:
                if c == "\\" and quote == '"':
                    j += 1
                elif c == quote:
                    quote = ""
            elif c in "\"'":
                quote = c
            elif c == "#":
                break
            elif c == "[":
                depth += 1
            elif c == "]":
                depth -= 1
            j += 1
        if depth <= 0:
            return i + 1
    return len(lines)


def set_key(text: str, dotted: str, value: Any) -> str:
    """`text` (a TOML document of tables and plain keys, like config/default.toml) with
    `dotted` = `value`: the key's line(s) replaced where it is written, else a new line at
    the top of its table, else a new table at the end."""
    table, _, key = dotted.rpartition(".")
    if not table:
        raise SweepError(f"{dotted}: expected a key inside a table (section.key)")
    lines = text.splitlines()
    new_line = f"{key} = {toml_value(value)}"
    key_re = re.compile(rf"^\s*{re.escape(key)}\s*=")
    current = ""
    header_at: int | None = None
    for i, line in enumerate(lines):
        header = _HEADER.match(line)
        if header:
            if current == table and header_at is not None:
                break
            current = header.group(1).strip()
            if current == table:
                header_at = i
            continue
        if current == table and key_re.match(line):
            end = _value_end(lines, i)
            lines[i:end] = [new_line]
            return "\n".join(lines) + "\n"
    if header_at is not None:
        lines.insert(header_at + 1, new_line)
    else:
        lines += ["", f"[{table}]", new_line]
    return "\n".join(lines) + "\n"


def write_config(base: Path, out: Path, values: dict[str, Any], header: str) -> None:
    """Writes the configuration `base` with `values` (dotted keys) to `out`. When `out` is
    in another folder than `base`, every relative path of `base` (the keys of [`PATH_KEYS`],
    written or defaulted, and a `run.scenario` path) is written absolute, resolved against
    `base`'s folder, so the copy names the same files."""
    text = base.read_text()
    try:
        parsed = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise SweepError(f"{base}: {err}") from err
    base_dir = base.resolve().parent
    out_dir = out.resolve().parent
    if out_dir != base_dir:
        for key, default in PATH_KEYS.items():
            value = _lookup(parsed, key)
            value = default if value is None else value
            if key not in values and isinstance(value, str) and not os.path.isabs(value):
                text = set_key(text, key, os.path.normpath(base_dir / value))
        scenario = _lookup(parsed, "run.scenario")
        if (
            "run.scenario" not in values
            and isinstance(scenario, str)
            and ("/" in scenario or scenario.endswith(".toml"))
            and not os.path.isabs(scenario)
        ):
            text = set_key(text, "run.scenario", os.path.normpath(base_dir / scenario))
    for key, value in values.items():
        text = set_key(text, key, value)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(header + text)
