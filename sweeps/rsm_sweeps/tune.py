"""`python -m rsm_sweeps tune TUNE.toml`: controller weights tuned with Ray Tune + Optuna.

A tune file (paths relative to its own folder):

    base = "../../config/default.toml"   # the configuration whose keys are tuned
    scenarios = ["paper-157", "paper-165"]  # names, scenario files, or tables
    # scenarios = [{ scenario = "paper-157", set = { "scenario.segment_duration_s" = 0.1 } }]
    set = { "plant.start.mode" = "at_speed" }  # optional: every evaluation, not written out
    num_samples = 32                  # Tune trials
    seed = 7                          # Optuna's TPE sampler seed
    metric = "rms_current_error_a"    # a number of `simulate --json`, averaged over scenarios
    penalty = 1000.0                  # optional: added per violated constraint
    max_concurrent = 2                # optional: default the cluster's CPUs
    include_base = true               # optional: the base's own values are the first trial
    out = "tuned.toml"                # optional: default <tune file stem>-best.toml beside it

    [space]
    "controller.nmpc.stage_weight_flux" = { loguniform = [30.0, 3000.0] }
    "controller.nmpc.stage_weight_voltage" = { loguniform = [1e-5, 1e-3] }
    # also { uniform = [lo, hi] }, { randint = [lo, hi] } (hi inclusive), { choice = [a, b] }

Each evaluation runs `rsm-hil simulate --config BASE --scenario S --set KEY=VALUE ... --json`
once per scenario. Objective: the mean of `metric` over the scenarios. A trial is feasible
when every scenario has zero hexagon violations, zero QP failures and a controller compute
p99 within the base's `run.deadline_budget_s`; an infeasible one scores the objective plus
`penalty` per violated (scenario, constraint), a failed simulation 10 x `penalty` per
scenario, and is listed as such. The best feasible trial's values are written into a copy
of the base file (its comments kept; relative paths made absolute when the copy is in
another folder), which `rsm-hil config check` must accept; every trial is written to
`<out>.trials.jsonl`.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import tempfile
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .cluster import ray_cluster
from .common import SweepError, find_binary, toml_value
from .tomledit import _lookup, write_config

#: The constraints, in the order they are reported.
CONSTRAINTS = ("hexagon_violations", "qp_failures", "compute_p99")


@dataclass
class Scenario:
    """One scenario of the set: `--scenario` (name or absolute path) and its own `--set`s."""

    scenario: str
    set: dict[str, Any] = field(default_factory=dict)


@dataclass
class TuneSpec:
    """A parsed tune file."""

    path: Path
    base: Path
    scenarios: list[Scenario]
    space: dict[str, tuple[str, list[Any]]]
    num_samples: int
    seed: int
    metric: str = "rms_current_error_a"
    set: dict[str, Any] = field(default_factory=dict)
    penalty: float = 1000.0
    max_concurrent: int | None = None
    include_base: bool = True
    out: Path | None = None


_DISTRIBUTIONS = {"loguniform", "uniform", "randint", "choice"}
_KEYS = {
    "base", "scenarios", "set", "num_samples", "seed", "metric", "penalty",
    "max_concurrent", "include_base", "out", "space",
}


def _number(name: str, value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def load_tune_file(path: Path) -> TuneSpec:
    """Parses and checks a tune file; every error names the key."""
    try:
        raw = tomllib.loads(path.read_text())
    except OSError as err:
        raise SweepError(f"{path}: {err.strerror or err}") from err
    except tomllib.TOMLDecodeError as err:
        raise SweepError(f"{path}: {err}") from err
    here = path.resolve().parent

    def fail(key: str, message: str) -> SweepError:
        return SweepError(f"{path}: {key}: {message}")

    unknown = sorted(set(raw) - _KEYS)
    if unknown:
        raise fail(unknown[0], "unknown key")
    for key in ("base", "scenarios", "space", "num_samples", "seed"):
        if key not in raw:
            raise fail(key, "missing")
    if not isinstance(raw["base"], str):
        raise fail("base", "expected a path")
    base = (here / raw["base"]).resolve()
    if not base.is_file():
        raise fail("base", f"no file {base}")

    def scenario_arg(value: str) -> str:
        is_path = "/" in value or value.endswith(".toml")
        return str((here / value).resolve()) if is_path else value

    scenarios: list[Scenario] = []
    if not isinstance(raw["scenarios"], list) or not raw["scenarios"]:
        raise fail("scenarios", "expected a non-empty array")
    for i, entry in enumerate(raw["scenarios"]):
        if isinstance(entry, str):
            scenarios.append(Scenario(scenario_arg(entry)))
        elif isinstance(entry, dict) and isinstance(entry.get("scenario"), str) and set(entry) <= {
            "scenario", "set"
        } and isinstance(entry.get("set", {}), dict):
            scenarios.append(Scenario(scenario_arg(entry["scenario"]), dict(entry.get("set", {}))))
        else:
            raise fail(f"scenarios[{i}]", 'expected a name, a path or { scenario = "...", set = {...} }')
    space: dict[str, tuple[str, list[Any]]] = {}
    if not isinstance(raw["space"], dict) or not raw["space"]:
        raise fail("space", "expected a non-empty table of keys")
    for key, dist in raw["space"].items():
        name = f"space.{key}"
        if not isinstance(dist, dict) or len(dist) != 1 or next(iter(dist)) not in _DISTRIBUTIONS:
            raise fail(name, "expected one of { loguniform = [lo, hi] }, { uniform = [lo, hi] }, "
                             "{ randint = [lo, hi] }, { choice = [...] }")
        kind, args = next(iter(dist.items()))
        if not isinstance(args, list) or not args:
            raise fail(name, f"{kind}: expected an array")
        if kind != "choice":
            if len(args) != 2 or not all(_number(name, a) for a in args) or not args[0] < args[1]:
                raise fail(name, f"{kind}: expected [lo, hi] with lo < hi")
            if kind == "loguniform" and args[0] <= 0:
                raise fail(name, "loguniform: expected lo > 0")
            if kind == "randint" and not all(isinstance(a, int) for a in args):
                raise fail(name, "randint: expected integers")
        space[key] = (kind, args)
    for key in ("num_samples", "seed"):
        if not isinstance(raw[key], int) or isinstance(raw[key], bool) or raw[key] < (1 if key == "num_samples" else 0):
            raise fail(key, "expected a positive integer" if key == "num_samples" else "expected an integer >= 0")
    spec = TuneSpec(path=path, base=base, scenarios=scenarios, space=space,
                    num_samples=raw["num_samples"], seed=raw["seed"])
    if "metric" in raw:
        if not isinstance(raw["metric"], str):
            raise fail("metric", "expected a field name of `simulate --json`")
        spec.metric = raw["metric"]
    if "set" in raw:
        if not isinstance(raw["set"], dict):
            raise fail("set", "expected a table of dotted keys")
        spec.set = dict(raw["set"])
    if "penalty" in raw:
        if not _number("penalty", raw["penalty"]) or raw["penalty"] <= 0:
            raise fail("penalty", "expected a number > 0")
        spec.penalty = float(raw["penalty"])
    if "max_concurrent" in raw:
        if not isinstance(raw["max_concurrent"], int) or raw["max_concurrent"] < 1:
            raise fail("max_concurrent", "expected an integer >= 1")
        spec.max_concurrent = raw["max_concurrent"]
    if "include_base" in raw:
        if not isinstance(raw["include_base"], bool):
            raise fail("include_base", "expected true or false")
        spec.include_base = raw["include_base"]
    if "out" in raw:
        if not isinstance(raw["out"], str):
            raise fail("out", "expected a path")
        spec.out = (here / raw["out"]).resolve()
    return spec


def set_args(values: dict[str, Any]) -> list[str]:
    """`--set KEY=VALUE` arguments, the values in TOML syntax."""
    args: list[str] = []
    for key, value in values.items():
        args += ["--set", f"{key}={toml_value(value)}"]
    return args


def resolved_config(binary: str, config: Path) -> dict[str, Any]:
    """The configuration as `rsm-hil config check` resolves it (defaults filled in).
    Raises SweepError with the checker's message when it is rejected."""
    cmd = [binary, "config", "check", str(config)]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise SweepError(f"rsm-hil config check {config}: {proc.stderr.strip() or proc.stdout.strip()}")
    try:
        return tomllib.loads(proc.stdout)
    except tomllib.TOMLDecodeError as err:
        raise SweepError(f"rsm-hil config check {config}: output is not TOML: {err}") from err


def evaluate(
    binary: str,
    spec: TuneSpec,
    values: dict[str, Any],
    budget_us: float,
) -> dict[str, Any]:
    """Runs every scenario with `values` and scores them (see the module doc). Returns
    {"objective", "mean_metric", "feasible", "violations": [...], "errors": [...],
    "per_scenario": [{"scenario", metric, "hexagon_violations", "qp_failures", "compute_p99_us"}]}."""
    per: list[dict[str, Any]] = []
    violations: list[str] = []
    errors: list[str] = []
    metric_values: list[float] = []
    for sc in spec.scenarios:
        cmd = [binary, "simulate", "--config", str(spec.base), "--scenario", sc.scenario, "--json"]
        cmd += set_args({**spec.set, **sc.set, **values})
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
        summary: Any = None
        if proc.returncode == 0:
            try:
                summary = json.loads(proc.stdout)
            except json.JSONDecodeError:
                summary = None
        value = summary.get(spec.metric) if isinstance(summary, dict) else None
        if not _number(spec.metric, value):
            tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
            errors.append(f"{sc.scenario}: simulate exited {proc.returncode}: {tail}")
            per.append({"scenario": sc.scenario, "error": errors[-1]})
            continue
        p99 = (summary.get("compute_us") or {}).get("p99")
        row = {
            "scenario": sc.scenario,
            spec.metric: value,
            "hexagon_violations": summary.get("hexagon_violations"),
            "qp_failures": summary.get("qp_failures"),
            "compute_p99_us": p99,
        }
        per.append(row)
        metric_values.append(float(value))
        if row["hexagon_violations"] != 0:
            violations.append(f"{sc.scenario}: {row['hexagon_violations']} hexagon violations")
        if row["qp_failures"] != 0:
            violations.append(f"{sc.scenario}: {row['qp_failures']} QP failures")
        if not _number("p99", p99) or p99 > budget_us:
            violations.append(f"{sc.scenario}: compute p99 {p99} us over the budget {budget_us:g} us")
    mean = sum(metric_values) / len(metric_values) if metric_values else float("nan")
    objective = (0.0 if math.isnan(mean) else mean) + spec.penalty * (
        len(violations) + 10 * len(errors)
    )
    return {
        "objective": objective,
        "mean_metric": mean,
        "feasible": not violations and not errors,
        "violations": violations,
        "errors": errors,
        "per_scenario": per,
    }


def _search_space(spec: TuneSpec) -> dict[str, Any]:
    from ray import tune

    space: dict[str, Any] = {}
    for key, (kind, args) in spec.space.items():
        if kind == "loguniform":
            space[key] = tune.loguniform(args[0], args[1])
        elif kind == "uniform":
            space[key] = tune.uniform(args[0], args[1])
        elif kind == "randint":
            space[key] = tune.randint(args[0], args[1] + 1)
        else:
            space[key] = tune.choice(args)
    return space


def _in_space(kind: str, args: list[Any], value: Any) -> bool:
    if kind == "choice":
        return value in args
    return _number("value", value) and args[0] <= value <= args[1]


def tune_weights(
    spec: TuneSpec,
    address: str = "local",
    binary: str | None = None,
    num_cpus: int | None = None,
    temp_dir: str | None = None,
    out: Path | None = None,
) -> dict[str, Any]:
    """Runs the tune of `spec` and writes the best feasible configuration. Returns
    {"out", "best": {values, objective, ...}, "base": the base's trial or None, "trials": [...]}.
    Raises SweepError when no trial is feasible (nothing is written)."""
    import optuna
    import ray
    from ray import tune
    from ray.tune.search.optuna import OptunaSearch

    binary_path = find_binary(binary)
    out = out or spec.out or spec.path.resolve().with_name(spec.path.stem + "-best.toml")
    resolved = resolved_config(binary_path, spec.base)
    budget = spec.set.get("run.deadline_budget_s", _lookup(resolved, "run.deadline_budget_s"))
    if not _number("budget", budget):
        raise SweepError(f"{spec.base}: no run.deadline_budget_s in the resolved configuration")
    budget_us = float(budget) * 1e6
    base_values = {key: spec.set.get(key, _lookup(resolved, key)) for key in spec.space}
    for key, value in base_values.items():
        if value is None:
            raise SweepError(f"{spec.path}: space.{key}: not a key of the configuration")

    points: list[dict[str, Any]] = []
    if spec.include_base:
        if all(_in_space(*spec.space[k], v) for k, v in base_values.items()):
            points.append(dict(base_values))
        else:
            print("tune: the base's values are outside the search space; not evaluated as a trial")

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    searcher = OptunaSearch(
        metric="objective",
        mode="min",
        sampler=optuna.samplers.TPESampler(seed=spec.seed),
        points_to_evaluate=points or None,
    )

    def trainable(config: dict[str, Any]) -> None:
        values = {key: config[key] for key in spec.space}
        result = evaluate(binary_path, spec, values, budget_us)
        tune.report({
            "objective": result["objective"],
            "mean_metric": result["mean_metric"],
            "feasible": result["feasible"],
            "detail": json.dumps(result),
        })

    with tempfile.TemporaryDirectory(prefix="rsm-tune-") as scratch:
        with ray_cluster(address, num_cpus=num_cpus, temp_dir=temp_dir):
            concurrent = spec.max_concurrent or max(1, int(ray.cluster_resources().get("CPU", 1)))
            storage = Path(temp_dir or scratch) / "tune-results"
            tuner = tune.Tuner(
                tune.with_resources(trainable, {"cpu": 1}),
                param_space=_search_space(spec),
                tune_config=tune.TuneConfig(
                    search_alg=searcher,
                    num_samples=spec.num_samples,
                    max_concurrent_trials=concurrent,
                ),
                run_config=tune.RunConfig(
                    storage_path=str(storage), name="rsm-tune", verbose=0
                ),
            )
            grid = tuner.fit()
    trials: list[dict[str, Any]] = []
    for number, result in enumerate(grid):
        if result.error is not None or not result.metrics or "detail" not in result.metrics:
            trials.append({"trial": number, "values": dict(result.config or {}),
                           "feasible": False, "objective": None,
                           "errors": [str(result.error)]})
            continue
        detail = json.loads(result.metrics["detail"])
        values = {key: result.config[key] for key in spec.space}
        trials.append({"trial": number, "values": values, **detail})
    feasible = [t for t in trials if t["feasible"]]
    base_trial = next((t for t in trials if spec.include_base and t["values"] == base_values), None)
    trials_file = out.with_name(out.name + ".trials.jsonl")
    out.parent.mkdir(parents=True, exist_ok=True)
    with open(trials_file, "w") as f:
        for t in sorted(trials, key=lambda t: (t["objective"] is None, t["objective"] or 0.0)):
            f.write(json.dumps(t, sort_keys=True) + "\n")
    if not feasible:
        raise SweepError(
            f"tune: none of {len(trials)} trials is feasible (see {trials_file}); nothing written"
        )
    best = min(feasible, key=lambda t: (t["objective"], json.dumps(t["values"], sort_keys=True)))
    header = (
        f"# Tuned by `python -m rsm_sweeps tune {spec.path}`: {len(trials)} trials"
        f" ({len(feasible)} feasible), seed {spec.seed}; mean {spec.metric} over"
        f" {len(spec.scenarios)} scenarios {best['mean_metric']!r}"
        + (f" (base {base_trial['mean_metric']!r})" if base_trial and base_trial["feasible"] else "")
        + ".\n# Tuned keys: "
        + ", ".join(f"{k} = {toml_value(v)}" for k, v in best["values"].items())
        + "\n"
    )
    write_config(spec.base, out, best["values"], header)
    resolved_config(binary_path, out)  # `rsm-hil config check` must accept it
    return {"out": str(out), "trials_file": str(trials_file), "best": best,
            "base": base_trial, "trials": trials}
