//! The recipe of the committed reference recording `recordings/reference-lockstep.mcap`,
//! shared by the test that checks it (`tests/replay_reference.rs`) and the command that
//! writes it (`examples/regenerate_reference_recording.rs`, run by
//! `scripts/regenerate-reference-recording.sh`). Library calls only (no test binary paths),
//! so that the example can include it.
//!
//! The recording: 0.09 s (360 cycles at 4 kHz) of the paper-157 torque steps (0, 29, 14.5,
//! 58, 0, -58, -14.5, -29, 0 N*m at 157 rad/s) with each segment shortened from 0.25 s to
//! 10 ms, plant started at speed, NMPC, `config/default.toml` otherwise, in lockstep
//! ([`rsm_hil::simulation::Simulation`]); every stream, the resolved configuration inside
//! with its paths relative to `recordings/`.

#![allow(dead_code)] // The example uses a part.

use std::path::{Path, PathBuf};

use rsm_config::{Config, ControllerKind, RunMode, Scenario, StartMode};
use rsm_hil::replay::record::{config_toml_relative_to, write_run_recording};
use rsm_hil::simulation::{CycleRecord, Simulation};
use rsm_machine::fem::MachineData;
use rsm_recordings::WriterOptions;

/// Cycles of the reference recording.
pub const CYCLES: u64 = 360;
/// Segment length of the compressed paper-157 scenario in s.
pub const SEGMENT_S: f64 = 0.01;
/// The run id stored in the recording.
pub const RUN_ID: &str = "reference-lockstep";

/// The repository.
pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The committed reference recording.
pub fn reference_path() -> PathBuf {
    repo().join("recordings").join("reference-lockstep.mcap")
}

/// Today's configuration of the reference run: `config/default.toml` with NMPC, lockstep,
/// the plant started at speed.
pub fn reference_config() -> Result<Config, Box<dyn std::error::Error>> {
    let mut config = Config::load(repo().join("config").join("default.toml"))?;
    config.controller.kind = ControllerKind::Nmpc;
    config.run.mode = RunMode::Lockstep;
    config.plant.start.mode = StartMode::AtSpeed;
    Ok(config)
}

/// The scenario of `config` (paper-157) with each segment [`SEGMENT_S`] long.
pub fn reference_scenario(config: &Config) -> Result<Scenario, Box<dyn std::error::Error>> {
    let mut scenario = config.load_scenario()?;
    scenario.segment_duration_s = SEGMENT_S;
    Ok(scenario)
}

/// The first [`CYCLES`] cycles of the reference run of `config` in lockstep, in one
/// process (its machine data file as `config` names it).
pub fn simulate_reference(config: &Config) -> Result<Vec<CycleRecord>, Box<dyn std::error::Error>> {
    let machine = MachineData::load(&config.machine.data_file)?;
    let mut simulation = Simulation::new(config, &machine, reference_scenario(config)?)?;
    Ok((0..CYCLES)
        .map(|_| simulation.step())
        .collect::<Result<_, _>>()?)
}

/// `config` as the reference recording at `path` stores it: TOML with its paths relative
/// to the recording's directory.
pub fn stored_toml(config: &Config, path: &Path) -> Result<String, Box<dyn std::error::Error>> {
    let dir = path.parent().ok_or("the recording has no directory")?;
    Ok(config_toml_relative_to(config, &std::path::absolute(dir)?)?)
}

/// Simulates today's reference run and writes it to `path`.
pub fn write_reference(path: &Path) -> Result<(), Box<dyn std::error::Error>> {
    let config = reference_config()?;
    let records = simulate_reference(&config)?;
    let toml = stored_toml(&config, path)?;
    write_run_recording(path, RUN_ID, toml, &records, &WriterOptions::default())?;
    Ok(())
}
