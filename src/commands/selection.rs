//! The options the commands that run a scenario share (`simulate`, `run`, `bench`): the
//! configuration file with its `--set` overrides, the scenario and the controller.

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::{Args, ValueEnum};
use rsm_config::{Config, ControllerKind, Override, is_scenario_path};

/// The current controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ControllerArg {
    /// CS-NMPC (eq. 14, RTI) with the offset-free EKF (eqs. 17-18).
    Nmpc,
    /// The gain-scheduled PI baseline with anti-windup.
    Pi,
}

impl From<ControllerArg> for ControllerKind {
    fn from(arg: ControllerArg) -> Self {
        match arg {
            ControllerArg::Nmpc => Self::Nmpc,
            ControllerArg::Pi => Self::Pi,
        }
    }
}

/// The options `run` and `simulate` share: the configuration file, the scenario and the
/// controller.
#[derive(Debug, Args)]
pub struct RunSelection {
    /// Run configuration (plant, controller, machine data, run).
    #[arg(long, value_name = "FILE", default_value = "config/default.toml")]
    pub config: PathBuf,
    /// Scenario: a name in the configuration's `run.scenarios_directory`, or a TOML file
    /// (contains `/` or ends in `.toml`; relative to the working directory). Default: the
    /// configuration's `run.scenario`.
    #[arg(long, value_name = "NAME|FILE")]
    pub scenario: Option<String>,
    /// Controller (default: the configuration's `controller.kind`).
    #[arg(long, value_enum)]
    pub controller: Option<ControllerArg>,
    /// Override a key of the configuration (dotted, e.g. `plant.dc_link.capacitance_f=2e-3`,
    /// `plant.sensors.current_gain_error[1]=0.02`) or of the scenario
    /// (`scenario.speed_ref_rad_s=120`, `scenario.torque_steps_nm=[0,40,0]`); the value in
    /// TOML syntax (a bare word is a string). Repeatable, checked as the file is; relative
    /// paths resolve against the configuration's directory. `--scenario` and
    /// `--controller` apply after these.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

impl RunSelection {
    /// The configuration file with the `--set` overrides, then the `--scenario` and
    /// `--controller` overrides ([`apply_selection`]), for a run in this process: the
    /// scenario overrides stay in the configuration ([`Config::load_scenario`]).
    pub fn load_config_in_process(&self) -> anyhow::Result<Config> {
        let overrides = self
            .set
            .iter()
            .map(|setting| Override::parse(setting))
            .collect::<Result<Vec<_>, _>>()?;
        let mut config = Config::load_with_overrides(&self.config, &overrides)?;
        apply_selection(
            &mut config,
            self.scenario.as_deref(),
            self.controller.map(Into::into),
        )?;
        Ok(config)
    }

    /// As [`RunSelection::load_config_in_process`], for processes that read the
    /// configuration from a file: a scenario with `scenario.KEY` overrides is written to a
    /// file of its own name under the temporary directory (named by its contents, so the
    /// same scenario reuses it) that `run.scenario` then names.
    pub fn load_config(&self) -> anyhow::Result<Config> {
        let mut config = self.load_config_in_process()?;
        if !config.scenario_overrides().is_empty() {
            let scenario = config.load_scenario()?;
            let text = scenario
                .to_toml_string()
                .context("cannot serialise the overridden scenario")?;
            let dir = std::env::temp_dir()
                .join("rsm-hil-scenarios")
                .join(format!("{:016x}", fnv1a(text.as_bytes())));
            std::fs::create_dir_all(&dir)
                .with_context(|| format!("{}: cannot create directory", dir.display()))?;
            let path = dir.join(format!("{}.toml", scenario.name));
            std::fs::write(&path, text)
                .with_context(|| format!("{}: cannot write file", path.display()))?;
            config.run.scenario = path.display().to_string();
            config.clear_scenario_overrides();
        }
        Ok(config)
    }
}

/// FNV-1a of `bytes` (a file name from contents; not a security hash).
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

/// Puts a `--scenario` and a `--controller` into `config`: a scenario file relative to the
/// working directory becomes absolute, since the configuration resolves it (and the
/// processes of `run` read it) elsewhere.
pub fn apply_selection(
    config: &mut Config,
    scenario: Option<&str>,
    controller: Option<ControllerKind>,
) -> anyhow::Result<()> {
    if let Some(kind) = controller {
        config.controller.kind = kind;
    }
    if let Some(scenario) = scenario {
        config.run.scenario = if is_scenario_path(scenario) && Path::new(scenario).is_relative() {
            std::path::absolute(scenario)
                .with_context(|| format!("--scenario {scenario}"))?
                .display()
                .to_string()
        } else {
            scenario.to_owned()
        };
    }
    Ok(())
}
