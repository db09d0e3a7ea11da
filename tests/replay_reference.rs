//! Regression guard: the committed lockstep recording `recordings/reference-lockstep.mcap`
//! still re-runs bit-identically with the current controller.
//!
//! The recording: 0.09 s (360 cycles at 4 kHz) of the paper-157 torque steps (0, 29, 14.5,
//! 58, 0, -58, -14.5, -29, 0 N*m at 157 rad/s) with each segment shortened from 0.25 s to
//! 10 ms, plant started at speed, NMPC, `config/default.toml` otherwise, in lockstep; every
//! stream, the resolved configuration inside with its paths relative to `recordings/`.
//!
//! When a change alters the controller's numbers on purpose (or the machine data, the
//! configuration defaults or the plant), this test fails at the first divergence;
//! regenerate the recording in the same commit and say why in the commit message:
//!
//! ```text
//! scripts/regenerate-reference-recording.sh
//! ```
//!
//! (it runs this test with `RSM_HIL_REGENERATE_REFERENCE=1`, which writes the file before
//! checking it).

mod replay_support;

use std::error::Error;

use replay_support::{
    config, machine, paper_157_compressed, reference_path, rsm_hil, simulate_cycles, texts,
    write_relocatable_recording,
};
use rsm_config::ControllerKind;
use rsm_controller::build_controller;
use rsm_hil::replay::open_recording;

/// Cycles of the reference recording.
const CYCLES: u64 = 360;
/// Segment length of the compressed paper-157 scenario in s.
const SEGMENT_S: f64 = 0.01;
/// Largest size the committed file may have.
const MAX_BYTES: u64 = 1 << 20;

fn regenerate() {
    let config = config(ControllerKind::Nmpc);
    let records = simulate_cycles(&config, paper_157_compressed(&config, SEGMENT_S), CYCLES);
    write_relocatable_recording(&reference_path(), &config, &records);
}

#[test]
fn the_reference_recording_reruns_bit_identically() -> Result<(), Box<dyn Error>> {
    if std::env::var_os("RSM_HIL_REGENERATE_REFERENCE").is_some() {
        regenerate();
    }
    let path = reference_path();
    let size = std::fs::metadata(&path)?.len();
    assert!(size < MAX_BYTES, "{} is {size} bytes", path.display());
    let loaded = open_recording(&path)?;
    assert!(loaded.warnings.is_empty(), "{:?}", loaded.warnings);
    // The stored paths are relative to recordings/: they resolve in any clone.
    let text = loaded.recording.config_toml.as_deref().unwrap_or_default();
    assert!(
        text.contains("data_file = \"../config/rsm_fem.json\""),
        "{text}"
    );
    let config = loaded.stored_config()?;
    let mut controller = build_controller(&config, &machine())?;
    let report = rsm_hil::replay::rerun(&loaded.recording, &mut controller);
    assert_eq!(report.cycles, CYCLES);
    assert_eq!(
        report.first_divergence, None,
        "regenerate: see the module documentation"
    );
    assert!(report.identical);

    let output = rsm_hil(&["replay", &path.display().to_string(), "--rerun"]);
    let (stdout, stderr) = texts(&output);
    assert_eq!(output.status.code(), Some(0), "{stdout}{stderr}");
    assert!(stdout.contains("identical:                yes"), "{stdout}");
    Ok(())
}
