#!/usr/bin/env bash
# Creates the Python virtual environment of the tests (.venv at the repository root, ignored
# by git) from sweeps/requirements.txt (every version pinned): the `mcap` reader and
# `mcap-ros2-support` that validate MCAP recordings, Ray (+ Tune) and Optuna of the
# `rsm_sweeps` package, websockets, pytest; then the `rsm_sweeps` package itself, as a path
# file (.pth) pointing at this work tree's sweeps/ (what an editable install does, without
# building a wheel), so `.venv/bin/python -m rsm_sweeps` runs the work tree's code.
# Idempotent and quiet: a venv whose stamp matches the requirements and the package's
# pyproject.toml is left as it is (under 1 s); otherwise pip brings it up to date (a fresh
# venv: 45-90 s from PyPI on the CI machine, ~740 MB).
set -euo pipefail
cd "$(dirname "$0")/.."

VENV=.venv
REQUIREMENTS=sweeps/requirements.txt
STAMP="$VENV/.rsm-requirements.sha256"
if [[ ! -x "$VENV/bin/python" ]]; then
    python3 -m venv "$VENV"
fi
want=$(cat "$REQUIREMENTS" sweeps/pyproject.toml | sha256sum | cut -d' ' -f1)
have=$(cat "$STAMP" 2>/dev/null || true)
SWEEPS="$PWD/sweeps"
# Ready: same stamp, every package found, and rsm_sweeps is this work tree's.
ready() {
    [[ "$want" == "$have" ]] && "$VENV/bin/python" -c "
import importlib.util as u, os, sys
names = ['mcap', 'mcap_ros2', 'ray', 'ray.tune', 'optuna', 'websockets', 'pytest', 'rsm_sweeps']
if any(u.find_spec(n) is None for n in names): sys.exit(1)
sys.exit(os.path.dirname(os.path.dirname(u.find_spec('rsm_sweeps').origin)) != sys.argv[1])
" "$SWEEPS" 2>/dev/null
}
if ! ready; then
    rm -f "$STAMP"
    "$VENV/bin/pip" install --quiet --disable-pip-version-check -r "$REQUIREMENTS"
    site=$("$VENV/bin/python" -c "import sysconfig; print(sysconfig.get_paths()['purelib'])")
    echo "$SWEEPS" > "$site/rsm_sweeps.pth"
    have=$want
    ready || { echo "setup-python.sh: the venv $VENV does not import its packages" >&2; exit 1; }
    echo "$want" > "$STAMP"
fi
echo "python venv ready: $VENV"
