#!/usr/bin/env bash
# Creates the Python virtual environment that validates MCAP recordings (.venv at the
# repository root, ignored by git): the `mcap` reader and `mcap-ros2-support` (CDR/ros2msg
# decoder). Idempotent: an existing environment with both packages is left as it is.
set -euo pipefail
cd "$(dirname "$0")/.."

VENV=.venv
if [[ ! -x "$VENV/bin/python" ]]; then
    python3 -m venv "$VENV"
fi
if ! "$VENV/bin/python" -c "import mcap, mcap_ros2" 2>/dev/null; then
    "$VENV/bin/pip" install --quiet --disable-pip-version-check mcap mcap-ros2-support
fi
"$VENV/bin/python" -c "import mcap, mcap_ros2; print('python venv ready:', '$VENV')"
