#!/usr/bin/env bash
# The README's test command: all set-up a fresh machine needs, then the whole test suite.
# - a Python virtual environment with the `mcap` packages that validate recordings;
# - the tests in release mode: the closed-loop and model tests are numerically heavy and
#   debug builds are about 4x slower.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup-python.sh
cargo test --workspace --release "$@"
