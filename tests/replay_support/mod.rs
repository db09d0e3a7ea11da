//! Shared setup of the `replay_*` and `report_*` tests: short lockstep recordings made in
//! process ([`rsm_hil::simulation`] written by [`rsm_hil::replay::record`], the layout of
//! the HIL recorder's lockstep recordings), and the CLI.

#![allow(dead_code)] // Each test binary uses a part.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use rsm_config::{Config, ControllerKind, RunMode, Scenario, StartMode};
use rsm_hil::replay::record::{config_toml_relative_to, write_run_recording};
use rsm_hil::simulation::{CycleRecord, Simulation};
use rsm_machine::fem::MachineData;
use rsm_recordings::WriterOptions;

/// The repository.
pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The committed reference recording.
pub fn reference_path() -> PathBuf {
    repo().join("recordings").join("reference-lockstep.mcap")
}

/// `config/default.toml` (paper-157, NMPC) as a lockstep run starting at speed, with the
/// controller `kind`.
pub fn config(kind: ControllerKind) -> Config {
    let mut config = Config::load(repo().join("config").join("default.toml")).expect("config");
    config.controller.kind = kind;
    config.run.mode = RunMode::Lockstep;
    config.plant.start.mode = StartMode::AtSpeed;
    config
}

/// The machine data of the repository.
pub fn machine() -> MachineData {
    MachineData::load(repo().join("config").join("rsm_fem.json")).expect("machine data")
}

/// The paper-157 scenario (157 rad/s, torque steps 0, 29, 14.5, 58, 0, -58, -14.5, -29,
/// 0 N*m) with each segment `segment_s` long instead of 0.25 s.
pub fn paper_157_compressed(config: &Config, segment_s: f64) -> Scenario {
    let mut scenario = config.load_scenario().expect("paper-157");
    scenario.segment_duration_s = segment_s;
    scenario
}

/// The first `cycles` cycles of `scenario` on the bench of `config`.
pub fn simulate_cycles(config: &Config, scenario: Scenario, cycles: u64) -> Vec<CycleRecord> {
    let mut simulation = Simulation::new(config, &machine(), scenario).expect("simulation");
    (0..cycles)
        .map(|_| simulation.step().expect("cycle"))
        .collect()
}

/// Records `records` of `config` at `path` (configuration paths absolute, as the
/// recorder stores them).
pub fn write_recording(path: &Path, config: &Config, records: &[CycleRecord]) {
    write_recording_chunked(path, config, records, &WriterOptions::default());
}

/// [`write_recording`] with writer `options` (small chunks: many chunks in a short file).
pub fn write_recording_chunked(
    path: &Path,
    config: &Config,
    records: &[CycleRecord],
    options: &WriterOptions,
) {
    let toml = config.to_toml_string().expect("config toml");
    write_run_recording(path, "test", toml, records, options).expect("recording");
}

/// Records `records` of `config` at `path` with the configuration's paths relative to the
/// recording's directory (the committed reference).
pub fn write_relocatable_recording(path: &Path, config: &Config, records: &[CycleRecord]) {
    let dir = path.parent().expect("a directory");
    let dir = std::path::absolute(dir).expect("absolute");
    let toml = config_toml_relative_to(config, &dir).expect("config toml");
    write_run_recording(
        path,
        "reference-lockstep",
        toml,
        records,
        &WriterOptions::default(),
    )
    .expect("recording");
}

/// A fresh directory for one test.
pub fn temp_dir(name: &str) -> PathBuf {
    rsm_test_support::scratch_dir(&format!("rsm-hil-{name}"))
}

/// A short NMPC lockstep recording (`cycles` cycles of paper-157 with 10 ms segments) at
/// `dir/name`.
pub fn short_recording(dir: &Path, name: &str, cycles: u64) -> PathBuf {
    let config = config(ControllerKind::Nmpc);
    let records = simulate_cycles(&config, paper_157_compressed(&config, 0.01), cycles);
    let path = dir.join(name);
    write_recording(&path, &config, &records);
    path
}

/// Runs `rsm-hil ARGS`.
pub fn rsm_hil(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_rsm-hil"))
        .args(args)
        .output()
        .expect("run rsm-hil")
}

/// stdout and stderr of an output, as text.
pub fn texts(output: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&output.stdout).into_owned(),
        String::from_utf8_lossy(&output.stderr).into_owned(),
    )
}
