//! `rsm-hil sweep plan`: a sweep file becomes a deterministic list of trials.
//!
//! A sweep file (TOML):
//!
//! ```toml
//! base = "../../config/default.toml"   # the base configuration, relative to this file
//! scenarios = ["paper-157", "paper-165"] # run.scenario of the trials (default: the base's)
//! controllers = ["nmpc", "pi"]          # controller.kind of the trials (default: the base's)
//! seed = 1                              # base seed (default 0), 0..=2^63-1
//! samples = 20                          # Monte Carlo samples per grid point (default 1)
//!
//! [set]                                 # overrides of every trial
//! "scenario.segment_duration_s" = 0.05
//!
//! [grid]                                # every combination of these values
//! "scenario.speed_ref_rad_s" = [100.0, 157.0]
//!
//! [monte_carlo]                         # one draw per sample
//! "controller.model.stator_resistance_ohm" = { normal = [0.5, 0.05] }
//! "plant.dc_link.supply_voltage_v" = { uniform = [540.0, 660.0] }
//! ```
//!
//! Keys are those of `rsm-hil simulate --set`. Trials run in this order: for each scenario,
//! each grid point (keys in sorted order, the last one fastest), each sample, each
//! controller. A sample point `p` (grid point times `samples` plus sample) has the seed
//! `splitmix64(seed ^ splitmix64(p)) >> 1`, shared by the controllers and scenarios of that
//! point (common random numbers: NMPC and PI see the same mismatch and the same noise); the
//! Monte Carlo values of the point are drawn from ChaCha8 seeded with it (stream 1, the
//! axes in sorted key order), and it is the trial's `plant.sensors.seed` override unless
//! the file sets that key.
//!
//! The plan checks what could never run: the sweep file's schema, keys unknown to the
//! configuration or the scenario, values of the wrong type, scenarios that do not exist,
//! a base or `[set]` that is invalid on its own. A value out of range on a grid or drawn by
//! Monte Carlo is a trial that fails (its error recorded), not a bad plan.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::SeedableRng;
use rand_distr::{Distribution as _, Normal, StandardUniform};
use rsm_config::{Config, ConfigError, Location, Override, SetProblemKind};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use toml::Spanned;

/// The key of the sensor-noise seed: a trial's seed goes there.
pub const SEED_KEY: &str = "plant.sensors.seed";
/// The key of the scenario.
pub const SCENARIO_KEY: &str = "run.scenario";
/// The key of the controller.
pub const CONTROLLER_KEY: &str = "controller.kind";
/// Most trials a plan may have.
pub const MAX_TRIALS: u64 = 10_000_000;

/// One trial: a JSON line of the trial list.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Trial {
    /// `t` and the index in 5 (or more) digits.
    pub id: String,
    /// Position in the list, from 0.
    pub index: u64,
    /// The seed of the trial's sample point (module documentation).
    pub seed: u64,
    /// Dotted key (as `--set` takes it) to JSON value.
    pub overrides: serde_json::Map<String, Value>,
    /// The base configuration file (absolute when planned; a relative one is relative to
    /// the trial file's directory).
    #[serde(default)]
    pub config: Option<String>,
}

/// The id of trial `index`.
pub fn trial_id(index: u64) -> String {
    format!("t{index:05}")
}

/// A sweep file that cannot be planned.
#[derive(Debug, thiserror::Error)]
pub enum SweepFileError {
    /// The file could not be read.
    #[error("{}: cannot read file: {reason}", path.display())]
    Read {
        /// The sweep file.
        path: PathBuf,
        /// The operating system's reason.
        reason: std::io::Error,
    },
    /// The file is not valid TOML or does not fit the schema, or a key or value is invalid.
    #[error("{}: {}{key}: {message}", path.display(), location.map_or_else(String::new, |l| format!("{l}: ")))]
    Invalid {
        /// The sweep file.
        path: PathBuf,
        /// Where in the file, when known.
        location: Option<Location>,
        /// The offending key of the sweep file, e.g. `grid."plant.dc_link.capacitance_f"`.
        key: String,
        /// What is wrong.
        message: String,
    },
}

/// A Monte Carlo axis.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
enum Distribution {
    /// `[mean, standard deviation]`.
    Normal([f64; 2]),
    /// `[low, high]`.
    Uniform([f64; 2]),
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SweepFile {
    base: Spanned<String>,
    #[serde(default)]
    scenarios: Option<Spanned<Vec<Spanned<String>>>>,
    #[serde(default)]
    controllers: Option<Spanned<Vec<Spanned<String>>>>,
    #[serde(default)]
    seed: Option<Spanned<u64>>,
    #[serde(default)]
    samples: Option<Spanned<u64>>,
    #[serde(default)]
    set: BTreeMap<String, Spanned<toml::Value>>,
    #[serde(default)]
    grid: BTreeMap<String, Spanned<Vec<Spanned<toml::Value>>>>,
    #[serde(default)]
    monte_carlo: BTreeMap<String, Spanned<Distribution>>,
}

/// SplitMix64's output function of `z` (Steele, Lea, Flood 2014).
pub fn splitmix64(z: u64) -> u64 {
    let mut z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The seed of sample point `point` of base seed `seed` (in 0..=2^63-1).
pub fn point_seed(seed: u64, point: u64) -> u64 {
    splitmix64(seed ^ splitmix64(point)) >> 1
}

/// A TOML value as JSON (integers stay integers); `None` for what JSON cannot hold
/// (non-finite floats, dates).
pub fn toml_to_json(value: &toml::Value) -> Option<Value> {
    Some(match value {
        toml::Value::String(s) => Value::String(s.clone()),
        toml::Value::Integer(i) => Value::from(*i),
        toml::Value::Float(f) => Value::Number(serde_json::Number::from_f64(*f)?),
        toml::Value::Boolean(b) => Value::Bool(*b),
        toml::Value::Datetime(_) => return None,
        toml::Value::Array(items) => {
            Value::Array(items.iter().map(toml_to_json).collect::<Option<_>>()?)
        }
        toml::Value::Table(table) => Value::Object(
            table
                .iter()
                .map(|(k, v)| Some((k.clone(), toml_to_json(v)?)))
                .collect::<Option<_>>()?,
        ),
    })
}

/// A JSON value as TOML (integers stay integers); `None` for `null` and integers beyond
/// i64.
pub fn json_to_toml(value: &Value) -> Option<toml::Value> {
    Some(match value {
        Value::Null => return None,
        Value::Bool(b) => toml::Value::Boolean(*b),
        Value::Number(n) => match n.as_i64() {
            Some(i) => toml::Value::Integer(i),
            None if n.is_u64() => return None,
            None => toml::Value::Float(n.as_f64()?),
        },
        Value::String(s) => toml::Value::String(s.clone()),
        Value::Array(items) => {
            toml::Value::Array(items.iter().map(json_to_toml).collect::<Option<_>>()?)
        }
        Value::Object(map) => toml::Value::Table(
            map.iter()
                .map(|(k, v)| Some((k.clone(), json_to_toml(v)?)))
                .collect::<Option<_>>()?,
        ),
    })
}

/// The overrides of a trial as `--set` overrides.
pub fn overrides_of(map: &serde_json::Map<String, Value>) -> Result<Vec<Override>, ConfigError> {
    map.iter()
        .map(|(key, value)| {
            let toml = json_to_toml(value).ok_or_else(|| ConfigError::Set {
                problems: vec![rsm_config::SetProblem {
                    setting: Some(format!("{key}={value}")),
                    key: key.clone(),
                    message: "null or an integer beyond 2^63-1 is no TOML value".to_owned(),
                    kind: SetProblemKind::Malformed,
                }],
            })?;
            Override::new(key, toml)
        })
        .collect()
}

/// Plans the sweep file `path` (module documentation).
pub fn plan(path: &Path) -> Result<Vec<Trial>, SweepFileError> {
    let text = std::fs::read_to_string(path).map_err(|reason| SweepFileError::Read {
        path: path.to_path_buf(),
        reason,
    })?;
    plan_text(&text, path)
}

/// Lexically removes `.` and `name/..`.
fn normalize(path: &Path) -> PathBuf {
    use std::path::Component;
    let mut out = PathBuf::new();
    for component in path.components() {
        match component {
            Component::CurDir => {}
            Component::ParentDir
                if matches!(out.components().next_back(), Some(Component::Normal(_))) =>
            {
                out.pop();
            }
            other => out.push(other),
        }
    }
    out
}

/// [`plan`] of `text`, the contents of `path`.
pub fn plan_text(text: &str, path: &Path) -> Result<Vec<Trial>, SweepFileError> {
    let at = |span: std::ops::Range<usize>| Some(Location::of_offset(text, span.start));
    let invalid = |span: Option<std::ops::Range<usize>>, key: &str, message: String| {
        SweepFileError::Invalid {
            path: path.to_path_buf(),
            location: span.and_then(at),
            key: key.to_owned(),
            message,
        }
    };
    let file = parse(text, path)?;

    // The base configuration, relative to the sweep file.
    let sweep_dir = std::path::absolute(path)
        .map_err(|reason| SweepFileError::Read {
            path: path.to_path_buf(),
            reason,
        })?
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_default();
    let base = normalize(&sweep_dir.join(file.base.get_ref()));
    let base_span = file.base.span();

    let seed = file.seed.as_ref().map_or(0, |s| *s.get_ref());
    if seed > i64::MAX as u64 {
        return Err(invalid(
            file.seed.as_ref().map(Spanned::span),
            "seed",
            "must be <= 2^63 - 1".to_owned(),
        ));
    }
    let samples = file.samples.as_ref().map_or(1, |s| *s.get_ref());
    if samples == 0 {
        return Err(invalid(
            file.samples.as_ref().map(Spanned::span),
            "samples",
            "must be >= 1".to_owned(),
        ));
    }

    // Every key once; the selection keys only through their lists.
    let mut seen: BTreeMap<&str, &str> = BTreeMap::new();
    let key_spans = file
        .set
        .iter()
        .map(|(k, v)| (k, "set", v.span()))
        .chain(file.grid.iter().map(|(k, v)| (k, "grid", v.span())))
        .chain(
            file.monte_carlo
                .iter()
                .map(|(k, v)| (k, "monte_carlo", v.span())),
        );
    for (key, table, span) in key_spans {
        let name = format!("{table}.\"{key}\"");
        if let Some(first) = seen.insert(key, table) {
            return Err(invalid(
                Some(span),
                &name,
                format!("the key is also in [{first}]"),
            ));
        }
        let reserved = [
            (SCENARIO_KEY, file.scenarios.is_some(), "scenarios"),
            (CONTROLLER_KEY, file.controllers.is_some(), "controllers"),
        ];
        for (reserved_key, listed, list) in reserved {
            if key == reserved_key && listed {
                return Err(invalid(
                    Some(span.clone()),
                    &name,
                    format!("is given by `{list}`; set it in one place"),
                ));
            }
        }
        if let Err(err) = Override::new(key, toml::Value::Boolean(true)) {
            return Err(invalid(Some(span), &name, config_message(&err)));
        }
    }

    // Fixed overrides.
    let mut fixed = Vec::new();
    for (key, value) in &file.set {
        let name = format!("set.\"{key}\"");
        let json = toml_to_json(value.get_ref()).ok_or_else(|| {
            invalid(
                Some(value.span()),
                &name,
                "is not representable in JSON".to_owned(),
            )
        })?;
        let o = Override::new(key, value.get_ref().clone())
            .map_err(|err| invalid(Some(value.span()), &name, config_message(&err)))?;
        fixed.push((key.clone(), json, o));
    }
    let fixed_overrides: Vec<Override> = fixed.iter().map(|(_, _, o)| o.clone()).collect();

    // Selections.
    let scenarios: Vec<(Option<String>, Option<std::ops::Range<usize>>)> = match &file.scenarios {
        Some(list) if list.get_ref().is_empty() => {
            return Err(invalid(
                Some(list.span()),
                "scenarios",
                "is empty".to_owned(),
            ));
        }
        Some(list) => list
            .get_ref()
            .iter()
            .map(|s| (Some(s.get_ref().clone()), Some(s.span())))
            .collect(),
        None => vec![(None, base_span.clone().into())],
    };
    let controllers: Vec<(Option<String>, Option<std::ops::Range<usize>>)> = match &file.controllers
    {
        Some(list) if list.get_ref().is_empty() => {
            return Err(invalid(
                Some(list.span()),
                "controllers",
                "is empty".to_owned(),
            ));
        }
        Some(list) => {
            let mut out = Vec::new();
            for c in list.get_ref() {
                if !matches!(c.get_ref().as_str(), "nmpc" | "pi") {
                    return Err(invalid(
                        Some(c.span()),
                        "controllers",
                        format!(
                            "unknown controller `{}`: expected `nmpc` or `pi`",
                            c.get_ref()
                        ),
                    ));
                }
                out.push((Some(c.get_ref().clone()), Some(c.span())));
            }
            out
        }
        None => vec![(None, None)],
    };
    let selection = |scenario: &Option<String>, controller: &Option<String>| {
        let mut overrides = fixed_overrides.clone();
        let mut json = Vec::new();
        if let Some(s) = scenario {
            json.push((SCENARIO_KEY.to_owned(), Value::String(s.clone())));
        }
        if let Some(c) = controller {
            json.push((CONTROLLER_KEY.to_owned(), Value::String(c.clone())));
        }
        for (key, value) in &json {
            if let Some(toml) = json_to_toml(value)
                && let Ok(o) = Override::new(key, toml)
            {
                overrides.push(o);
            }
        }
        (overrides, json)
    };

    // The base with [set], each scenario and each controller must be valid on its own.
    for (scenario, scenario_span) in &scenarios {
        for (controller, controller_span) in &controllers {
            let (overrides, _) = selection(scenario, controller);
            if let Err(err) = load_all(&base, &overrides) {
                if let Some((key, value)) = fixed_culprit(&err, &file.set) {
                    return Err(invalid(
                        Some(value.span()),
                        &format!("set.\"{key}\""),
                        err.message(),
                    ));
                }
                let (span, key) = match (&err, scenario, controller) {
                    (Problem::Scenario(_), Some(_), _) => (scenario_span.clone(), "scenarios"),
                    (Problem::Config(e), _, Some(_)) if mentions(e, "controller.") => {
                        (controller_span.clone(), "controllers")
                    }
                    _ if !fixed_overrides.is_empty() => {
                        (Some(base_span.clone()), "base (with [set])")
                    }
                    _ => (Some(base_span.clone()), "base"),
                };
                return Err(invalid(span, key, err.message()));
            }
        }
    }

    // Grid values and Monte Carlo axes: a key the schema does not know or a value of the
    // wrong type can never run.
    let (first_scenario, first_controller) = (&scenarios[0].0, &controllers[0].0);
    let check_value = |key: &str, name: &str, value: &Spanned<toml::Value>| {
        let o = Override::new(key, value.get_ref().clone())
            .map_err(|err| invalid(Some(value.span()), name, config_message(&err)))?;
        let (mut overrides, _) = selection(first_scenario, first_controller);
        overrides.push(o);
        match load_all(&base, &overrides) {
            Err(Problem::Config(err) | Problem::Scenario(err)) if is_schema(&err) => {
                Err(invalid(Some(value.span()), name, config_message(&err)))
            }
            _ => Ok(()),
        }
    };
    let mut axes: Vec<(String, Vec<Value>)> = Vec::new();
    for (key, values) in &file.grid {
        let name = format!("grid.\"{key}\"");
        if values.get_ref().is_empty() {
            return Err(invalid(
                Some(values.span()),
                &name,
                "has no values".to_owned(),
            ));
        }
        let mut json_values = Vec::new();
        for value in values.get_ref() {
            let json = toml_to_json(value.get_ref()).ok_or_else(|| {
                invalid(
                    Some(value.span()),
                    &name,
                    "is not representable in JSON".to_owned(),
                )
            })?;
            check_value(key, &name, value)?;
            json_values.push(json);
        }
        axes.push((key.clone(), json_values));
    }
    let mut draws: Vec<(String, Distribution)> = Vec::new();
    for (key, distribution) in &file.monte_carlo {
        let name = format!("monte_carlo.\"{key}\"");
        let span = distribution.span();
        let bad = |message: &str| Err(invalid(Some(span.clone()), &name, message.to_owned()));
        let probe = match *distribution.get_ref() {
            Distribution::Normal([mean, sd]) => {
                if !mean.is_finite() || !sd.is_finite() || sd < 0.0 {
                    return bad("normal = [mean, sd] needs a finite mean and a finite sd >= 0");
                }
                mean
            }
            Distribution::Uniform([lo, hi]) => {
                if !lo.is_finite() || !hi.is_finite() || lo > hi {
                    return bad("uniform = [low, high] needs finite bounds, low <= high");
                }
                lo
            }
        };
        check_value(
            key,
            &name,
            &Spanned::new(span.clone(), toml::Value::Float(probe)),
        )?;
        draws.push((key.clone(), *distribution.get_ref()));
    }
    let user_seed = seen.contains_key(SEED_KEY);

    let points: u64 = axes
        .iter()
        .try_fold(1u64, |n, (_, values)| n.checked_mul(values.len() as u64))
        .and_then(|n| n.checked_mul(samples))
        .unwrap_or(u64::MAX);
    let total = points
        .checked_mul(scenarios.len() as u64)
        .and_then(|n| n.checked_mul(controllers.len() as u64))
        .unwrap_or(u64::MAX);
    if total > MAX_TRIALS {
        return Err(invalid(
            None,
            "(top level)",
            format!("the plan has {total} trials, more than {MAX_TRIALS}"),
        ));
    }

    let config = base.display().to_string();
    let mut trials = Vec::new();
    for (scenario, _) in &scenarios {
        for point in 0..points {
            let grid_index = point / samples;
            let point_seed = point_seed(seed, point);
            let mut overrides = serde_json::Map::new();
            for (key, json, _) in &fixed {
                overrides.insert(key.clone(), json.clone());
            }
            // Grid point `grid_index`: the last axis fastest.
            let mut rest = grid_index;
            for (key, values) in axes.iter().rev() {
                let n = values.len() as u64;
                let value = values
                    .get((rest % n) as usize)
                    .cloned()
                    .unwrap_or(Value::Null);
                overrides.insert(key.clone(), value);
                rest /= n;
            }
            let mut rng = ChaCha8Rng::seed_from_u64(point_seed);
            rng.set_stream(1);
            for (key, distribution) in &draws {
                let x = match *distribution {
                    Distribution::Normal([mean, sd]) => Normal::new(mean, sd)
                        .map(|d| d.sample(&mut rng))
                        .unwrap_or(mean),
                    Distribution::Uniform([lo, hi]) => {
                        let u: f64 = StandardUniform.sample(&mut rng);
                        lo + (hi - lo) * u
                    }
                };
                overrides.insert(
                    key.clone(),
                    serde_json::Number::from_f64(x).map_or(Value::Null, Value::Number),
                );
            }
            if !user_seed {
                overrides.insert(SEED_KEY.to_owned(), Value::from(point_seed));
            }
            for (controller, _) in &controllers {
                let mut overrides = overrides.clone();
                let (_, selected) = selection(scenario, controller);
                overrides.extend(selected);
                let index = trials.len() as u64;
                trials.push(Trial {
                    id: trial_id(index),
                    index,
                    seed: point_seed,
                    overrides,
                    config: Some(config.clone()),
                });
            }
        }
    }
    Ok(trials)
}

fn parse(text: &str, path: &Path) -> Result<SweepFile, SweepFileError> {
    let deserializer = toml::Deserializer::parse(text).map_err(|err| SweepFileError::Invalid {
        path: path.to_path_buf(),
        location: err.span().map(|s| Location::of_offset(text, s.start)),
        key: "(syntax)".to_owned(),
        message: err.message().trim().to_owned(),
    })?;
    serde_path_to_error::deserialize(deserializer).map_err(|err| {
        // Spanned values add a private field to the path.
        let key = err
            .path()
            .to_string()
            .replace(".$__serde_spanned_private_value", "");
        let inner = err.into_inner();
        SweepFileError::Invalid {
            path: path.to_path_buf(),
            location: inner.span().map(|s| Location::of_offset(text, s.start)),
            key: if key == "." {
                "(top level)".to_owned()
            } else {
                key
            },
            message: inner.message().trim().to_owned(),
        }
    })
}

/// Loading a trial's configuration or its scenario failed.
enum Problem {
    Config(ConfigError),
    Scenario(ConfigError),
}

impl Problem {
    fn message(&self) -> String {
        match self {
            Self::Config(e) | Self::Scenario(e) => config_message(e),
        }
    }
}

/// The `[set]` entry an error of the base with `[set]` is about.
fn fixed_culprit<'s>(
    err: &Problem,
    set: &'s BTreeMap<String, Spanned<toml::Value>>,
) -> Option<(&'s String, &'s Spanned<toml::Value>)> {
    let (Problem::Config(ConfigError::Set { problems })
    | Problem::Scenario(ConfigError::Set { problems })) = err
    else {
        return None;
    };
    let setting = problems.iter().find_map(|p| p.setting.as_deref())?;
    set.iter().find(|(key, value)| {
        Override::new(key, value.get_ref().clone()).is_ok_and(|o| o.setting() == setting)
    })
}

/// The configuration `base` with `overrides`, and its scenario.
fn load_all(base: &Path, overrides: &[Override]) -> Result<(), Problem> {
    let config = Config::load_with_overrides(base, overrides).map_err(Problem::Config)?;
    config.load_scenario().map_err(Problem::Scenario)?;
    Ok(())
}

/// Whether `err` is a problem of an override's key or type (not of a value's range).
fn is_schema(err: &ConfigError) -> bool {
    match err {
        ConfigError::Set { problems } => problems
            .iter()
            .any(|p| p.setting.is_some() && p.kind != SetProblemKind::Range),
        ConfigError::Schema { .. } | ConfigError::Syntax { .. } => true,
        _ => false,
    }
}

/// Whether a problem of `err` is at a key starting with `prefix`.
fn mentions(err: &ConfigError, prefix: &str) -> bool {
    match err {
        ConfigError::Set { problems } => problems.iter().any(|p| p.key.starts_with(prefix)),
        ConfigError::Invalid { problems, .. } => problems.iter().any(|p| p.key.starts_with(prefix)),
        ConfigError::Schema { key, .. } => key.starts_with(prefix),
        _ => false,
    }
}

/// A configuration error on one line.
fn config_message(err: &ConfigError) -> String {
    err.to_string().replace('\n', "; ")
}

/// Writes `trials` as JSON lines.
pub fn write_trials(trials: &[Trial], out: &mut impl Write) -> std::io::Result<()> {
    for trial in trials {
        serde_json::to_writer(&mut *out, trial)?;
        out.write_all(b"\n")?;
    }
    Ok(())
}
