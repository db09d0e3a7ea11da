"""Command line: `python -m rsm_sweeps run|tune ...` (`--help` for each)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .common import SweepError


def _cluster_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--address",
        default="local",
        help="`local` (default): a private Ray cluster on this machine, all its CPUs; "
        "`auto`: the Ray cluster this machine is part of (after `ray start`); "
        "`ray://HOST:PORT`: a remote cluster through Ray Client",
    )
    parser.add_argument("--binary", help="the rsm-hil binary (default $RSM_HIL, rsm-hil on PATH, "
                        "or target/release/rsm-hil of this repository)")
    parser.add_argument("--num-cpus", type=int, help="CPUs of a local cluster (default all)")
    parser.add_argument("--temp-dir", help="session folder of a local cluster (default a new "
                        "temporary folder, removed afterwards)")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m rsm_sweeps", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="run a trial list (rsm-hil sweep plan) as Ray tasks")
    run.add_argument("trials", type=Path, help="trial list, JSON lines")
    run.add_argument("--out", type=Path, required=True,
                     help="results file (JSON lines sorted by index); ids already in it are skipped")
    run.add_argument("--chunk", type=int, help="trials per Ray task, run in one rsm-hil process "
                     "(default: at most 32, and at least 4 tasks per CPU); 1: one `--index` run a trial")
    _cluster_options(run)

    tune = sub.add_parser("tune", help="tune controller weights with Ray Tune + Optuna")
    tune.add_argument("tune_file", type=Path, help="tune file (TOML; see rsm_sweeps.tune)")
    tune.add_argument("--out", type=Path, help="the best configuration (default the tune file's `out`)")
    _cluster_options(tune)

    args = parser.parse_args(argv)
    try:
        if args.command == "run":
            from .run import run_campaign

            counts = run_campaign(args.trials, args.out, address=args.address, binary=args.binary,
                                  num_cpus=args.num_cpus, temp_dir=args.temp_dir,
                                  chunk=args.chunk)
            print(f"{counts['trials']} trials: {counts['ran']} ran ({counts['failed']} failed), "
                  f"{counts['skipped']} already in {args.out}; cluster start {counts['start_s']:.1f} s, "
                  f"trials {counts['run_s']:.1f} s")
            return 0
        from .tune import load_tune_file, tune_weights

        spec = load_tune_file(args.tune_file)
        report = tune_weights(spec, address=args.address, binary=args.binary,
                              num_cpus=args.num_cpus, temp_dir=args.temp_dir, out=args.out)
        trials = report["trials"]
        infeasible = [t for t in trials if not t["feasible"]]
        best = report["best"]
        print(f"{len(trials)} trials, {len(infeasible)} infeasible")
        for t in infeasible:
            print(f"  infeasible {json.dumps(t['values'])}: "
                  + "; ".join(t.get("violations", []) + t.get("errors", [])))
        if report["base"] is not None:
            print(f"base: {report['base']['mean_metric']!r} ({'feasible' if report['base']['feasible'] else 'infeasible'})")
        print(f"best: {best['mean_metric']!r} with {json.dumps(best['values'])}")
        print(f"wrote {report['out']} (every trial: {report['trials_file']})")
        return 0
    except SweepError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
