#!/usr/bin/env bash
# Regenerates recordings/reference-lockstep.mcap, the committed lockstep recording that
# tests/replay_reference.rs re-runs bit-identically with the current controller.
#
# Run it when a change alters the controller's numbers on purpose (or the machine data,
# the configuration defaults or the plant), commit the new file in the same commit, and say
# in the commit message why the numbers changed. What the recording holds is documented in
# tests/replay_reference.rs.
set -euo pipefail
cd "$(dirname "$0")/.."
RSM_HIL_REGENERATE_REFERENCE=1 cargo test -p rsm-hil --test replay_reference
ls -l recordings/reference-lockstep.mcap
