//! Shared setup of the `simulate_*` tests: the repository's default configuration and
//! machine data, and runs of the paper's scenarios.

#![allow(dead_code)] // Each test binary uses a part.

use std::path::{Path, PathBuf};

use rsm_config::{Config, ControllerKind, Scenario, VsiModel};
use rsm_hil::simulation::{SimulationRun, simulate};
use rsm_machine::fem::MachineData;

/// `config/` of the repository.
pub fn config_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("config")
}

/// `config/default.toml` with `controller.kind = kind` and `plant.vsi = vsi`.
pub fn config(kind: ControllerKind, vsi: VsiModel) -> Config {
    let mut config = Config::load(config_dir().join("default.toml")).expect("default config");
    config.controller.kind = kind;
    config.plant.vsi = vsi;
    config
}

/// The machine data of the default configuration.
pub fn machine() -> MachineData {
    MachineData::load(config_dir().join("rsm_fem.json")).expect("machine data")
}

/// The scenario `name` of `config/scenarios/`.
pub fn scenario(name: &str) -> Scenario {
    Scenario::load_by_name_or_path(name, &config_dir().join("scenarios")).expect("scenario")
}

/// A scenario of `steps` at `speed_rad_s` (segments of `segment_s`), named `name`.
pub fn custom_scenario(name: &str, speed_rad_s: f64, segment_s: f64, steps: &[f64]) -> Scenario {
    let text = format!(
        "speed_ref_rad_s = {speed_rad_s:?}\nsegment_duration_s = {segment_s:?}\n\
         torque_steps_nm = {steps:?}\n"
    );
    Scenario::from_toml(&text, Path::new(&format!("{name}.toml"))).expect("scenario")
}

/// The whole run of the scenario `name` with the default configuration, `kind` and `vsi`.
pub fn run_paper(name: &str, kind: ControllerKind, vsi: VsiModel) -> SimulationRun {
    simulate(&config(kind, vsi), &machine(), scenario(name)).expect("simulation")
}
