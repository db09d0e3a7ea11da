//! Loading what a run needs besides its configuration: the machine data of
//! `machine.data_file` and the scenario of `run.scenario`. Every command, process and
//! campaign trial loads them here, so a bad machine data file is reported the same way
//! everywhere (`CONFIG: machine.data_file: REASON`).

use std::path::PathBuf;

use rsm_config::{Config, ConfigError, Scenario};
use rsm_machine::fem::{MachineData, MachineDataError};

/// A run's machine data or scenario could not be loaded (bad input: exit code 2 in the CLI).
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// The machine data file of the configuration.
    #[error("{}: machine.data_file", config.display())]
    Machine {
        /// The configuration file that names it ([`Config::file`]).
        config: PathBuf,
        /// Why it could not be loaded.
        #[source]
        source: MachineDataError,
    },
    /// The scenario (not found, or invalid).
    #[error(transparent)]
    Scenario(#[from] ConfigError),
}

/// The machine data of `config`'s `machine.data_file`.
pub fn machine_data(config: &Config) -> Result<MachineData, LoadError> {
    MachineData::load(&config.machine.data_file).map_err(|source| LoadError::Machine {
        config: config.file().to_path_buf(),
        source,
    })
}

/// The machine data and the scenario (with its `scenario.KEY` overrides) of `config`.
pub fn machine_and_scenario(config: &Config) -> Result<(MachineData, Scenario), LoadError> {
    let machine = machine_data(config)?;
    let scenario = config.load_scenario()?;
    Ok((machine, scenario))
}

impl From<LoadError> for crate::hil::setup::SetupError {
    fn from(err: LoadError) -> Self {
        match err {
            LoadError::Machine { config, source } => Self::Machine { config, source },
            LoadError::Scenario(err) => Self::Config(err),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A missing machine data file is named with the configuration file and the key, and
    /// keeps the machine-data error as its source (what makes the CLI exit with 2).
    #[test]
    fn a_missing_machine_data_file_names_the_configuration_and_the_key() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
        let path = root.join("config/default.toml");
        let mut config = match Config::load(&path) {
            Ok(config) => config,
            Err(err) => panic!("{err}"),
        };
        config.machine.data_file = root.join("config/no-such-machine.json");
        match machine_and_scenario(&config) {
            Err(err @ LoadError::Machine { .. }) => {
                assert_eq!(
                    err.to_string(),
                    format!("{}: machine.data_file", path.display())
                );
                let source = std::error::Error::source(&err).map(ToString::to_string);
                assert!(
                    source.is_some_and(|s| s.contains("no-such-machine.json")),
                    "{err:?}"
                );
            }
            other => panic!("{other:?}"),
        }
        config.machine.data_file = root.join("config/rsm_fem.json");
        config.run.scenario = "no-such-scenario".to_owned();
        assert!(matches!(
            machine_and_scenario(&config),
            Err(LoadError::Scenario(ConfigError::ScenarioNotFound { .. }))
        ));
    }
}
