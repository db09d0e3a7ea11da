//! Scenarios: the torque and speed profile of a run (authors-simulation §1.2-1.3).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::check::Checker;
use crate::error::ConfigError;
use crate::overrides::Override;
use crate::parse::{parse_toml, read_text};

/// Times within this fraction of a segment before a segment boundary count as on the
/// boundary, so that sampling instants k * T_s computed in floating point never fall into
/// the previous segment by rounding.
const BOUNDARY_TOLERANCE: f64 = 1e-9;

/// A scenario file: a constant load-machine speed reference and a piecewise-constant
/// RSM torque reference of equal-length segments.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// The scenario's name: the file stem (not a key of the file).
    #[serde(skip)]
    pub name: String,
    /// The file it was loaded from (not a key of the file).
    #[serde(skip)]
    pub file: PathBuf,
    /// What the scenario is for (free text). Optional, default empty.
    #[serde(default)]
    pub description: String,
    /// Load-machine (mechanical) speed reference in rad/s, in [-1000, 1000].
    pub speed_ref_rad_s: f64,
    /// Duration of each torque segment in s, in (0, 3600].
    pub segment_duration_s: f64,
    /// RSM torque reference of each segment in N m, each in [-1000, 1000]; 1..=100000 segments.
    pub torque_steps_nm: Vec<f64>,
    /// Start of the first segment in s, in [0, 3600]; before it the torque reference is 0.
    /// Default 0 (nominal k * 0.25 s; the authors' first controller call is at 0.24 ms
    /// and its segments after the first are one call longer, §1.3).
    #[serde(default)]
    pub start_time_s: f64,
}

impl Scenario {
    /// Loads a scenario: a `name_or_path` that contains `/` or ends in `.toml` is a path
    /// (relative to the working directory); otherwise it is the name of
    /// `<scenarios_dir>/<name>.toml`.
    pub fn load_by_name_or_path(
        name_or_path: &str,
        scenarios_dir: &Path,
    ) -> Result<Self, ConfigError> {
        Self::load_by_name_or_path_with_overrides(name_or_path, scenarios_dir, &[])
    }

    /// [`Scenario::load_by_name_or_path`] with the `scenario.KEY` overrides of `overrides`
    /// applied ([`Scenario::from_toml_with_overrides`]).
    pub fn load_by_name_or_path_with_overrides(
        name_or_path: &str,
        scenarios_dir: &Path,
        overrides: &[Override],
    ) -> Result<Self, ConfigError> {
        let load = |path: &Path| {
            let text = read_text(path)?;
            Self::from_toml_with_overrides(&text, path, overrides)
        };
        if is_scenario_path(name_or_path) {
            return load(Path::new(name_or_path));
        }
        let path = scenarios_dir.join(format!("{name_or_path}.toml"));
        if !path.is_file() {
            let reason = std::fs::metadata(&path).err().unwrap_or_else(|| {
                std::io::Error::new(std::io::ErrorKind::InvalidInput, "not a regular file")
            });
            return Err(ConfigError::ScenarioNotFound {
                name: name_or_path.to_owned(),
                path,
                reason,
            });
        }
        load(&path)
    }

    /// Loads and validates the scenario file `path`.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = read_text(path)?;
        Self::from_toml(&text, path)
    }

    /// Parses and validates `text`, the contents of `path` (used in error messages and for
    /// the name).
    pub fn from_toml(text: &str, path: &Path) -> Result<Self, ConfigError> {
        let scenario: Self = parse_toml(path, text)?;
        scenario.finish(path)
    }

    /// Names a scenario just deserialised from the file `path` and validates it.
    pub(crate) fn finish(self, path: &Path) -> Result<Self, ConfigError> {
        let mut scenario = self;
        scenario.name = path
            .file_stem()
            .map(|stem| stem.to_string_lossy().into_owned())
            .unwrap_or_default();
        scenario.file = path.to_path_buf();
        let mut checker = Checker::default();
        scenario.check(&mut checker);
        let problems = checker.into_problems();
        if problems.is_empty() {
            Ok(scenario)
        } else {
            Err(ConfigError::Invalid {
                path: path.to_path_buf(),
                problems,
            })
        }
    }

    fn check(&self, checker: &mut Checker) {
        let mut s = checker.section("");
        s.range("speed_ref_rad_s", self.speed_ref_rad_s, -1000.0, 1000.0);
        s.positive("segment_duration_s", self.segment_duration_s, 3600.0);
        s.range("start_time_s", self.start_time_s, 0.0, 3600.0);
        if self.torque_steps_nm.is_empty() || self.torque_steps_nm.len() > 100_000 {
            s.problem(
                "torque_steps_nm",
                format!("({} values)", self.torque_steps_nm.len()),
                "must have 1..=100000 values",
            );
        }
        s.range_each("torque_steps_nm", &self.torque_steps_nm, -1000.0, 1000.0);
    }

    /// The RSM torque reference in N m at run time `t_s` (the plant's time of the sampling
    /// instant): 0 before `start_time_s`, the last step's value after the end.
    /// Allocation-free and panic-free (real-time path).
    pub fn torque_ref_at(&self, t_s: f64) -> f64 {
        let since_start_s = t_s - self.start_time_s;
        if since_start_s.is_nan() || since_start_s < 0.0 {
            return 0.0;
        }
        let segment = (since_start_s / self.segment_duration_s + BOUNDARY_TOLERANCE).floor();
        let last = self.torque_steps_nm.len().saturating_sub(1);
        // `as usize` saturates; `segment` is >= 0 here.
        let index = (segment as usize).min(last);
        self.torque_steps_nm.get(index).copied().unwrap_or(0.0)
    }

    /// End of the last segment in s: `start_time_s` + segments * `segment_duration_s`.
    pub fn duration_s(&self) -> f64 {
        self.start_time_s + self.torque_steps_nm.len() as f64 * self.segment_duration_s
    }

    /// The scenario as TOML (the file's keys, with defaults filled in).
    pub fn to_toml_string(&self) -> Result<String, toml::ser::Error> {
        toml::to_string(self)
    }
}

/// Whether `name_or_path` names a scenario file (it contains a path separator or ends in
/// `.toml`) rather than a scenario in the scenario directory: the one rule of `run.scenario`
/// and of every `--scenario` option.
pub fn is_scenario_path(name_or_path: &str) -> bool {
    name_or_path.contains('/')
        || name_or_path.contains(std::path::MAIN_SEPARATOR)
        || name_or_path.ends_with(".toml")
}
