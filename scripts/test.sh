#!/usr/bin/env bash
# The README's test command: all set-up a fresh machine needs, then the whole test suite.
# - a Python virtual environment (.venv) with the pinned packages of sweeps/requirements.txt:
#   `mcap` to validate recordings, Ray/Tune/Optuna for the rsm_sweeps package, pytest;
# - the Rust tests in release mode: the closed-loop and model tests are numerically heavy and
#   debug builds are about 4x slower;
# - the Python tests of sweeps/ (Ray and Ray Tune on a local 2-CPU cluster, about a minute)
#   against target/release/rsm-hil. Ray's usage statistics stay off, and its files stay in
#   pytest's temporary folder.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup-python.sh
cargo test --workspace --release "$@"
# The binary the Python tests drive (already built by the line above; a no-op then).
cargo build --release --quiet --bin rsm-hil
RAY_USAGE_STATS_ENABLED=0 .venv/bin/python -m pytest -q -p no:cacheprovider sweeps/tests
