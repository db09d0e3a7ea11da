//! Regression guard of the committed lockstep recording `recordings/reference-lockstep.mcap`
//! (what it holds: `tests/reference_support/mod.rs`). Three checks, each failing at the
//! first difference:
//!
//! - [`the_reference_recording_reruns_bit_identically`]: the current controller, fed the
//!   recorded measurements and setpoints, answers bit for bit as recorded (a change of the
//!   controller's numbers). It cannot see the plant: the measurements are the recorded ones.
//! - [`the_stored_configuration_resimulates_every_stream_bit_identically`]: the whole closed
//!   loop (plant, inverter model, controller; [`rsm_hil::simulation::Simulation`]) re-run in
//!   lockstep from the configuration stored in the recording gives every recorded stream
//!   (measurement, setpoint, actuation, controller state and the plant's truth) bit for bit
//!   (`value_bits`): a change of the plant's numbers.
//! - [`the_stored_configuration_is_today_s_default`]: the stored configuration is what
//!   `config/default.toml` and the configuration defaults give today (a change of either).
//!
//! When a change alters these numbers on purpose, regenerate the recording in the same
//! commit and say why in the commit message:
//!
//! ```text
//! scripts/regenerate-reference-recording.sh
//! ```
//!
//! (a separate command, `examples/regenerate_reference_recording.rs`, followed by this test;
//! the test itself never writes the file).

mod reference_support;
mod replay_support;

use std::error::Error;

use reference_support::{
    CYCLES, reference_config, reference_path, simulate_reference, stored_toml,
};
use replay_support::{machine, rsm_hil, texts};
use rsm_controller::build_controller;
use rsm_hil::replay::{LoadedRecording, open_recording};
use rsm_ipc::{Actuation, ControllerState, Measurement, PlantTruth, Setpoint};

/// Largest size the committed file may have.
const MAX_BYTES: u64 = 1 << 20;
/// The variable the regeneration used to be requested with (now a separate command).
const OLD_REGENERATE_VARIABLE: &str = "RSM_HIL_REGENERATE_REFERENCE";

fn load_reference() -> Result<LoadedRecording, Box<dyn Error>> {
    assert!(
        std::env::var_os(OLD_REGENERATE_VARIABLE).is_none(),
        "{OLD_REGENERATE_VARIABLE} no longer regenerates anything: run \
         scripts/regenerate-reference-recording.sh"
    );
    let path = reference_path();
    let size = std::fs::metadata(&path)?.len();
    assert!(size < MAX_BYTES, "{} is {size} bytes", path.display());
    let loaded = open_recording(&path)?;
    assert!(loaded.warnings.is_empty(), "{:?}", loaded.warnings);
    Ok(loaded)
}

#[test]
fn the_reference_recording_reruns_bit_identically() -> Result<(), Box<dyn Error>> {
    let loaded = load_reference()?;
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

    let path = reference_path();
    let output = rsm_hil(&["replay", &path.display().to_string(), "--rerun"]);
    let (stdout, stderr) = texts(&output);
    assert_eq!(output.status.code(), Some(0), "{stdout}{stderr}");
    assert!(stdout.contains("identical:                yes"), "{stdout}");
    Ok(())
}

/// The first cycle at which `recorded` and `simulated` (the words of one stream, cycle by
/// cycle) differ, with both words.
fn first_difference<const N: usize>(
    recorded: &[[u64; N]],
    simulated: &[[u64; N]],
) -> Option<(usize, [u64; N], [u64; N])> {
    recorded
        .iter()
        .zip(simulated)
        .position(|(r, s)| r != s)
        .map(|k| (k, recorded[k], simulated[k]))
}

#[test]
fn the_stored_configuration_resimulates_every_stream_bit_identically() -> Result<(), Box<dyn Error>>
{
    let loaded = load_reference()?;
    let config = loaded.stored_config()?;
    let records = simulate_reference(&config)?;
    let recording = &loaded.recording;
    macro_rules! compare {
        ($t:ty, $field:ident) => {{
            let recorded: Vec<_> = recording.samples::<$t>().map(|s| s.value_bits()).collect();
            let simulated: Vec<_> = records.iter().map(|r| r.$field.value_bits()).collect();
            assert_eq!(
                recorded.len(),
                simulated.len(),
                "{}: recorded samples",
                stringify!($t)
            );
            assert_eq!(
                first_difference(&recorded, &simulated),
                None,
                "{}: (cycle, recorded bits, re-simulated bits) of the first difference; \
                 regenerate: see the module documentation",
                stringify!($t)
            );
        }};
    }
    compare!(PlantTruth, truth);
    compare!(Measurement, measurement);
    compare!(Setpoint, setpoint);
    compare!(Actuation, actuation);
    compare!(ControllerState, state);
    // Not trivial: the truth moves (the torque steps reach the plant).
    let torques: Vec<f64> = records.iter().map(|r| r.truth.torque_rsm_nm).collect();
    let max = torques.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let min = torques.iter().copied().fold(f64::INFINITY, f64::min);
    assert!(max > 29.0 && min < -29.0, "torque {min}..{max} N*m");
    Ok(())
}

#[test]
fn the_stored_configuration_is_today_s_default() -> Result<(), Box<dyn Error>> {
    let loaded = load_reference()?;
    let stored = loaded.recording.config_toml.as_deref().unwrap_or_default();
    let today = stored_toml(&reference_config()?, &reference_path())?;
    let mut stored: toml::Table = toml::from_str(stored)?;
    let mut today: toml::Table = toml::from_str(&today)?;
    // Where a recorder would write is no input of the run (the regenerating clone's path).
    for table in [&mut stored, &mut today] {
        if let Some(toml::Value::Table(recording)) = table.get_mut("recording") {
            recording.remove("directory");
        }
    }
    for (section, value) in &today {
        assert_eq!(
            stored.get(section),
            Some(value),
            "[{section}] of the stored configuration (left) is not today's default (right); \
             regenerate: see the module documentation"
        );
    }
    assert_eq!(
        stored.len(),
        today.len(),
        "sections: {:?}",
        stored.keys().collect::<Vec<_>>()
    );
    Ok(())
}
