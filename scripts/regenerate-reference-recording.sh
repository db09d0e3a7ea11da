#!/usr/bin/env bash
# Regenerates recordings/reference-lockstep.mcap, the committed lockstep recording that
# tests/replay_reference.rs checks (the controller re-run on its inputs, the whole closed
# loop re-simulated from its stored configuration, and that configuration against today's
# config/default.toml).
#
# Run it when a change alters the numbers on purpose (the controller, the plant, the machine
# data, config/default.toml or the configuration defaults), commit the new file in the same
# commit, and say in the commit message why the numbers changed. What the recording holds:
# tests/reference_support/mod.rs.
#
# Writing is a separate command (examples/regenerate_reference_recording.rs), never a test:
# the test only reads the committed file. It runs afterwards as the check of what was written.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo run --release -p rsm-hil --example regenerate_reference_recording
ls -l recordings/reference-lockstep.mcap
cargo test --release -p rsm-hil --test replay_reference
