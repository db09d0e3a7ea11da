//! `rsm-hil config`: validate and print configuration and scenario files.

use std::path::PathBuf;

use anyhow::Context;
use clap::Subcommand;
use rsm_config::{Config, ControllerKind, Scenario};
use rsm_hil::loader::machine_data;
use rsm_machine::greybox::GreyBoxFlux;

/// Subcommands of `rsm-hil config`.
#[derive(Debug, Subcommand)]
pub enum ConfigCommand {
    /// Validate a run configuration and print it resolved, as TOML.
    ///
    /// Checks the file strictly (unknown keys, types, ranges), the files it points to
    /// (machine data, grey-box flux fit when the controller is the NMPC) and its scenario,
    /// then prints every value after defaults with all paths resolved. Errors name the
    /// file, the key and the reason, and exit with code 2.
    Check {
        /// The configuration file.
        #[arg(default_value = "config/default.toml")]
        file: PathBuf,
    },
    /// Validate a scenario and print it as TOML with its duration.
    Scenario {
        /// A scenario name (a file NAME.toml in the scenario directory) or a path to a
        /// scenario file (contains "/" or ends in ".toml").
        name: String,
        /// Directory of the named scenarios.
        #[arg(long, default_value = "config/scenarios")]
        scenarios_dir: PathBuf,
    },
}

/// Runs a `config` subcommand.
pub fn run(command: ConfigCommand) -> anyhow::Result<()> {
    match command {
        ConfigCommand::Check { file } => check(&file),
        ConfigCommand::Scenario {
            name,
            scenarios_dir,
        } => {
            let scenario = Scenario::load_by_name_or_path(&name, &scenarios_dir)?;
            print!("{}", scenario_toml(&scenario)?);
            Ok(())
        }
    }
}

fn check(file: &std::path::Path) -> anyhow::Result<()> {
    let config = Config::load(file)?;
    let machine = machine_data(&config)?;
    if config.controller.kind == ControllerKind::Nmpc {
        GreyBoxFlux::load(&config.controller.model.flux_fit_file)
            .with_context(|| format!("{}: controller.model.flux_fit_file", file.display()))?;
    }
    let scenario = config
        .load_scenario()
        .with_context(|| format!("{}: run.scenario", file.display()))?;
    let text = config
        .to_toml_string()
        .with_context(|| format!("{}: cannot print the configuration", file.display()))?;
    println!("# {}: valid", file.display());
    println!("{}", scenario_summary(&scenario));
    if config.plant.shaft.total_inertia_kg_m2.is_none() {
        println!(
            "# plant.shaft.total_inertia_kg_m2 (from the machine data): {} kg m^2",
            machine.shaft.total_inertia_kg_m2
        );
    }
    print!("{text}");
    Ok(())
}

fn scenario_toml(scenario: &Scenario) -> anyhow::Result<String> {
    let text = scenario
        .to_toml_string()
        .with_context(|| format!("{}: cannot print the scenario", scenario.file.display()))?;
    Ok(format!("{}\n{text}", scenario_summary(scenario)))
}

/// A TOML comment line naming the scenario, its file, its segments and its duration.
fn scenario_summary(scenario: &Scenario) -> String {
    format!(
        "# scenario `{}` ({}): {} segments, {} s",
        scenario.name,
        scenario.file.display(),
        scenario.torque_steps_nm.len(),
        scenario.duration_s()
    )
}
