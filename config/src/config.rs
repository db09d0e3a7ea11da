//! The run configuration: one TOML file, every key documented in `config/default.toml`.

use std::path::{Component, Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::check::Checker;
use crate::controller::{ControllerConfig, ControllerKind};
use crate::error::{ConfigError, Problem};
use crate::overrides::Override;
use crate::parse::{parse_toml, read_text};
use crate::plant::PlantConfig;
use crate::run::{RecordingConfig, RunConfig};
use crate::scenario::{Scenario, is_scenario_path};

/// `[machine]`: the machine data.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MachineConfig {
    /// The machine data file (FEM flux maps and bench parameters, JSON), relative to the
    /// configuration file's directory. Default `rsm_fem.json`. Must exist.
    pub data_file: PathBuf,
}

impl Default for MachineConfig {
    fn default() -> Self {
        Self {
            data_file: PathBuf::from("rsm_fem.json"),
        }
    }
}

/// A complete run configuration. Every section and key is optional in the file (a missing
/// one takes the default, which is the paper's setup); unknown keys are errors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// The file this configuration was loaded from, as given (empty for [`Config::default`]).
    #[serde(skip)]
    file: PathBuf,
    /// `[machine]`.
    pub machine: MachineConfig,
    /// `[plant]`.
    pub plant: PlantConfig,
    /// `[controller]`.
    pub controller: ControllerConfig,
    /// `[run]`.
    pub run: RunConfig,
    /// `[recording]`.
    pub recording: RecordingConfig,
    /// The `scenario.KEY` overrides [`Config::load_scenario`] applies (not a key of the
    /// file; not written by [`Config::to_toml_string`]).
    #[serde(skip)]
    pub(crate) scenario_overrides: Vec<Override>,
}

impl Config {
    /// Loads, resolves and validates the configuration file `path`.
    ///
    /// Relative paths inside (`machine.data_file`, `controller.model.flux_fit_file`,
    /// `run.scenarios_directory`, a `run.scenario` that is a path, `recording.directory`)
    /// are resolved against the directory of `path` and made absolute. The machine data
    /// file must exist, and so must the flux fit file when `controller.kind = "nmpc"`.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, ConfigError> {
        let path = path.as_ref();
        let text = read_text(path)?;
        Self::from_toml(&text, path)
    }

    /// As [`Config::load`] for `text`, the contents of the file `path`.
    pub fn from_toml(text: &str, path: &Path) -> Result<Self, ConfigError> {
        let config: Self = parse_toml(path, text)?;
        config.finish(path)
    }

    /// Resolves the paths of a configuration just deserialised from the file `path` and
    /// validates it.
    pub(crate) fn finish(self, path: &Path) -> Result<Self, ConfigError> {
        let mut config = self;
        config.file = path.to_path_buf();
        config.run.migrate();
        let base_dir = std::path::absolute(path)
            .map_err(|reason| ConfigError::Read {
                path: path.to_path_buf(),
                reason,
            })?
            .parent()
            .map(Path::to_path_buf)
            .unwrap_or_default();
        config.resolve_paths(&base_dir);
        let mut problems = config.problems();
        problems.extend(config.missing_files());
        if problems.is_empty() {
            Ok(config)
        } else {
            Err(ConfigError::Invalid {
                path: path.to_path_buf(),
                problems,
            })
        }
    }

    /// The file this configuration was loaded from, as given to [`Config::load`].
    pub fn file(&self) -> &Path {
        &self.file
    }

    /// Every range and consistency problem of the values (not the file checks of
    /// [`Config::load`]); empty when the configuration is valid. Useful after changing a
    /// loaded configuration in code.
    pub fn problems(&self) -> Vec<Problem> {
        let mut checker = Checker::default();
        self.run.check(&mut checker);
        self.plant.check(&mut checker, self.run.period_s());
        self.controller.check(&mut checker);
        checker.into_problems()
    }

    /// Runs at `rate_hz` instead of the file's rate: [`RunConfig::set_rate_hz`] (the budget
    /// and the wait margins capped to the period) and
    /// [`PlantConfig::fit_internal_step`] (the plant's step made to divide the period).
    /// Check the result with [`Config::problems`].
    pub fn set_rate_hz(&mut self, rate_hz: f64) {
        self.run.set_rate_hz(rate_hz);
        self.plant.fit_internal_step(self.run.period_s());
    }

    /// Loads the scenario `run.scenario` (a name in `run.scenarios_directory` or a path),
    /// with the `scenario.KEY` overrides of [`Config::load_with_overrides`] applied.
    pub fn load_scenario(&self) -> Result<Scenario, ConfigError> {
        Scenario::load_by_name_or_path_with_overrides(
            &self.run.scenario,
            &self.run.scenarios_directory,
            &self.scenario_overrides,
        )
    }

    /// The configuration as TOML, every value included (defaults filled in, paths resolved).
    pub fn to_toml_string(&self) -> Result<String, toml::ser::Error> {
        toml::to_string(self)
    }

    fn resolve_paths(&mut self, base_dir: &Path) {
        let resolve = |p: &mut PathBuf| {
            if p.is_relative() {
                *p = normalize(&base_dir.join(&*p));
            }
        };
        resolve(&mut self.machine.data_file);
        resolve(&mut self.controller.model.flux_fit_file);
        resolve(&mut self.run.scenarios_directory);
        resolve(&mut self.recording.directory);
        if is_scenario_path(&self.run.scenario) && Path::new(&self.run.scenario).is_relative() {
            self.run.scenario = normalize(&base_dir.join(&self.run.scenario))
                .display()
                .to_string();
        }
    }

    fn missing_files(&self) -> Vec<Problem> {
        let mut files = vec![("machine.data_file", &self.machine.data_file)];
        if self.controller.kind == ControllerKind::Nmpc {
            files.push((
                "controller.model.flux_fit_file",
                &self.controller.model.flux_fit_file,
            ));
        }
        files
            .into_iter()
            .filter(|(_, file)| !file.is_file())
            .map(|(key, file)| Problem {
                key: key.to_owned(),
                value: format!("\"{}\"", file.display()),
                reason: match std::fs::metadata(file) {
                    Ok(_) => "is not a regular file".to_owned(),
                    Err(err) => format!("cannot read file: {err}"),
                },
            })
            .collect()
    }
}

/// Removes `.` and `name/..` components lexically (the paths may not exist yet).
fn normalize(path: &Path) -> PathBuf {
    let mut out = PathBuf::new();
    for component in path.components() {
        match component {
            Component::CurDir => {}
            Component::ParentDir => {
                if matches!(out.components().next_back(), Some(Component::Normal(_))) {
                    out.pop();
                } else {
                    out.push(component);
                }
            }
            other => out.push(other),
        }
    }
    out
}
