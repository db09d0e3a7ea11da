//! Run configuration and scenarios of rsm-hil: a strict TOML schema with validation.
//!
//! - [`Config`] ([`Config::load`]): one file describes a run; `config/default.toml` is the
//!   paper's setup and documents every key with its meaning, unit and valid range.
//! - [`Scenario`] ([`Scenario::load_by_name_or_path`]): the torque and speed profile.
//! - [`ConfigError`]: every message names the file, the full dotted key and the reason,
//!   e.g. `config/x.toml: plant.dc_link.capacitance_f = 0: must be > 0`.
//!
//! - [`Override`] ([`Config::load_with_overrides`]): `--set KEY=VALUE` overrides of the
//!   configuration's and the scenario's keys, checked as the file is.
//!
//! Unknown keys, wrong types, NaN or infinite values and out-of-range values are errors.
//! Enumerations are lowercase strings. Every key may be left out; it then takes its
//! default (the value in `config/default.toml`).

mod check;
mod config;
pub mod controller;
mod error;
mod overrides;
mod parse;
pub mod plant;
pub mod range;
pub mod run;
mod scenario;

pub use config::{Config, MachineConfig};
pub use controller::{
    ControllerConfig, ControllerKind, EkfConfig, ModelConfig, NmpcConfig, PiConfig,
    ReferencesConfig, Terminal, TerminalCost,
};
pub use error::{ConfigError, Location, Problem, SetProblem, SetProblemKind};
pub use overrides::{Override, SCENARIO_PREFIX, toml_text};
pub use plant::{
    DcLinkConfig, FluxInterpolation, Integrator, LoadMachineConfig, PlantConfig, SensorsConfig,
    ShaftConfig, StartConfig, StartMode, VsiModel,
};
pub use range::{IntRange, RealRange};
pub use run::{
    BridgeConfig, LegacyControllerWait, MissPolicy, Placement, RealtimeConfig, RecordingConfig,
    RunConfig, RunMode, WaitConfig, WaitStrategy,
};
pub use scenario::{Scenario, is_scenario_path};
