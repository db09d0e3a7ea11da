//! `--set KEY=VALUE` overrides: a dotted key of the configuration (or `scenario.KEY` of the
//! scenario) and a value in TOML syntax, applied to the parsed TOML table before it is
//! deserialised, so that the same schema (unknown keys, types) and the same range checks
//! run as for a file, with the same dotted keys.
//!
//! - Keys: segments of `A-Z a-z 0-9 _ -` joined by `.`; the last one may index an array,
//!   `plant.sensors.current_gain_error[1]` (an array the file leaves out is taken from the
//!   defaults of `config/default.toml`).
//! - Values: TOML (`0.5`, `1e-3`, `"paper-165"`, `[0, 40, 0]`, `true`); a bare word that is
//!   no TOML value (`pi`, `paper-165`) is the string it spells.
//! - `scenario.KEY` overrides the key `KEY` of the scenario file (`speed_ref_rad_s`,
//!   `segment_duration_s`, `torque_steps_nm`, `start_time_s`, `description`); the
//!   configuration keeps them and applies them in [`Config::load_scenario`].
//! - Paths set by an override (`machine.data_file`, a `run.scenario` file, ...) resolve
//!   against the base configuration's directory, as the file's own.
//! - A problem of a key an override set is reported as `--set KEY=VALUE: reason`
//!   ([`ConfigError::Set`]); problems of the file's own keys keep their usual message.

use std::fmt;
use std::path::Path;

use serde::de::DeserializeOwned;

use crate::config::Config;
use crate::error::{ConfigError, SetProblem, SetProblemKind};
use crate::parse::{parse_toml, read_text};
use crate::scenario::Scenario;

/// The prefix of the keys that override the scenario.
pub const SCENARIO_PREFIX: &str = "scenario.";

/// One segment of a dotted key: `name` or `name[index]`.
#[derive(Debug, Clone, PartialEq, Eq)]
enum Segment {
    Key(String),
    Index(String, usize),
}

/// One `KEY=VALUE` override (module documentation).
#[derive(Debug, Clone, PartialEq)]
pub struct Override {
    key: String,
    segments: Vec<Segment>,
    value: toml::Value,
    setting: String,
}

impl Override {
    /// Parses `KEY=VALUE` as given to `--set`. A malformed setting (no `=`, a bad key, a
    /// value that is neither TOML nor a bare word) is a [`ConfigError::Set`] error.
    pub fn parse(setting: &str) -> Result<Self, ConfigError> {
        let malformed = |message: String| ConfigError::Set {
            problems: vec![SetProblem {
                setting: Some(setting.to_owned()),
                key: setting.split('=').next().unwrap_or("").trim().to_owned(),
                message,
                kind: SetProblemKind::Malformed,
            }],
        };
        let Some((key, text)) = setting.split_once('=') else {
            return Err(malformed("expected KEY=VALUE".to_owned()));
        };
        let key = key.trim();
        let segments = parse_key(key).map_err(malformed)?;
        let value = parse_value(text.trim()).map_err(malformed)?;
        Ok(Self {
            key: key.to_owned(),
            segments,
            value,
            setting: setting.to_owned(),
        })
    }

    /// The override of `key` with `value` (its setting text is `key=<value as TOML>`).
    pub fn new(key: &str, value: toml::Value) -> Result<Self, ConfigError> {
        let setting = format!("{key}={}", toml_text(&value));
        let segments = parse_key(key).map_err(|message| ConfigError::Set {
            problems: vec![SetProblem {
                setting: Some(setting.clone()),
                key: key.to_owned(),
                message,
                kind: SetProblemKind::Malformed,
            }],
        })?;
        Ok(Self {
            key: key.to_owned(),
            segments,
            value,
            setting,
        })
    }

    /// The dotted key, e.g. `plant.dc_link.capacitance_f` or `scenario.speed_ref_rad_s`.
    pub fn key(&self) -> &str {
        &self.key
    }

    /// The value.
    pub fn value(&self) -> &toml::Value {
        &self.value
    }

    /// `KEY=VALUE` as given (or as [`Override::new`] wrote it).
    pub fn setting(&self) -> &str {
        &self.setting
    }

    /// Whether the override is of a scenario key (`scenario.KEY`).
    pub fn is_scenario(&self) -> bool {
        self.key.starts_with(SCENARIO_PREFIX)
    }

    /// The value as written in the setting (after `=`).
    fn value_text(&self) -> &str {
        self.setting
            .split_once('=')
            .map_or("", |(_, value)| value.trim())
    }

    /// The key within its file: without `scenario.` for a scenario key.
    fn file_key(&self) -> &str {
        self.key.strip_prefix(SCENARIO_PREFIX).unwrap_or(&self.key)
    }

    /// The segments within its file.
    fn file_segments(&self) -> &[Segment] {
        if self.is_scenario() {
            self.segments.get(1..).unwrap_or(&[])
        } else {
            &self.segments
        }
    }

    /// Whether a problem at `key` (a key within the file) concerns this override: the same
    /// key, a key inside it (`name[2]`, `name.sub`) or the section that holds it.
    fn concerns(&self, key: &str) -> bool {
        let own = self.file_key();
        related(own, key) || related(key, own)
    }
}

impl fmt::Display for Override {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.setting)
    }
}

/// Whether `inner` is `outer` or a key inside it.
fn related(outer: &str, inner: &str) -> bool {
    inner == outer
        || inner
            .strip_prefix(outer)
            .is_some_and(|rest| rest.starts_with('.') || rest.starts_with('['))
}

/// A TOML value as one would write it after `=` (inline).
pub fn toml_text(value: &toml::Value) -> String {
    value.to_string()
}

fn parse_key(key: &str) -> Result<Vec<Segment>, String> {
    if key.is_empty() {
        return Err("expected KEY=VALUE: the key is empty".to_owned());
    }
    let word = |s: &str| {
        !s.is_empty()
            && s.chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
    };
    let parts: Vec<&str> = key.split('.').collect();
    let last = parts.len() - 1;
    let mut segments = Vec::with_capacity(parts.len());
    for (i, part) in parts.iter().enumerate() {
        if let Some((name, rest)) = part.split_once('[') {
            let index = rest
                .strip_suffix(']')
                .and_then(|digits| digits.parse::<usize>().ok());
            match index {
                Some(index) if word(name) && i == last => {
                    segments.push(Segment::Index(name.to_owned(), index));
                }
                Some(_) if word(name) => {
                    return Err(format!(
                        "key `{key}`: only the last part of a key may index an array"
                    ));
                }
                _ => {
                    return Err(format!(
                        "key `{key}`: `{part}` is not `name` or `name[index]`"
                    ));
                }
            }
        } else if word(part) {
            segments.push(Segment::Key((*part).to_owned()));
        } else {
            return Err(format!(
                "key `{key}`: parts must be non-empty names of letters, digits, `_` and `-` \
                 joined by `.`"
            ));
        }
    }
    Ok(segments)
}

/// A value in TOML syntax, or a bare word (letters, digits, `_ - . / +`, starting with a
/// letter) as the string it spells.
fn parse_value(text: &str) -> Result<toml::Value, String> {
    if text.is_empty() {
        return Err("expected KEY=VALUE: the value is empty (a string is written \"\")".to_owned());
    }
    if let Ok(mut table) = toml::from_str::<toml::Table>(&format!("v = {text}\n"))
        && table.len() == 1
        && let Some(value) = table.remove("v")
    {
        return Ok(value);
    }
    let bare = text.starts_with(|c: char| c.is_ascii_alphabetic())
        && text
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "_-./+".contains(c));
    if bare {
        Ok(toml::Value::String(text.to_owned()))
    } else {
        Err(format!(
            "the value `{text}` is not TOML (numbers `1.5`, strings \"text\", arrays [1, 2], \
             true/false)"
        ))
    }
}

/// Writes `value` at `segments` into `table`. `defaults` supplies an array the table leaves
/// out when an element of it is set.
fn apply(
    table: &mut toml::Table,
    segments: &[Segment],
    value: toml::Value,
    defaults: Option<&toml::Table>,
) -> Result<(), String> {
    let Some((last, parents)) = segments.split_last() else {
        return Err("the key is empty".to_owned());
    };
    let mut current = table;
    let mut current_defaults = defaults;
    let mut walked = String::new();
    for segment in parents {
        let Segment::Key(name) = segment else {
            return Err("only the last part of a key may index an array".to_owned());
        };
        if !walked.is_empty() {
            walked.push('.');
        }
        walked.push_str(name);
        current_defaults = current_defaults
            .and_then(|d| d.get(name))
            .and_then(toml::Value::as_table);
        let entry = current
            .entry(name.clone())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        current = match entry {
            toml::Value::Table(inner) => inner,
            _ => return Err(format!("`{walked}` is a value, not a table of keys")),
        };
    }
    match last {
        Segment::Key(name) => {
            current.insert(name.clone(), value);
        }
        Segment::Index(name, index) => {
            if !current.contains_key(name) {
                let default = current_defaults.and_then(|d| d.get(name)).cloned();
                match default {
                    Some(array @ toml::Value::Array(_)) => {
                        current.insert(name.clone(), array);
                    }
                    _ => {
                        return Err(format!(
                            "`{name}` has no array to index here: set the whole array \
                             (`{name}=[...]`)"
                        ));
                    }
                }
            }
            let Some(toml::Value::Array(array)) = current.get_mut(name) else {
                return Err(format!("`{name}` is not an array"));
            };
            let len = array.len();
            let Some(slot) = array.get_mut(*index) else {
                return Err(format!(
                    "index {index} is out of range (the array has {len} values)"
                ));
            };
            *slot = value;
        }
    }
    Ok(())
}

/// `T` from `text` (the file `path`) with `overrides` applied. Without overrides this is
/// exactly the file's parse.
fn deserialize_with<T: DeserializeOwned>(
    text: &str,
    path: &Path,
    overrides: &[&Override],
    defaults: Option<&toml::Table>,
) -> Result<T, ConfigError> {
    if overrides.is_empty() {
        return parse_toml(path, text);
    }
    let mut table: toml::Table = match toml::from_str(text) {
        Ok(table) => table,
        // The file's own syntax error, with its location.
        Err(_) => return parse_toml(path, text),
    };
    let mut problems = Vec::new();
    for o in overrides {
        if let Err(message) = apply(&mut table, o.file_segments(), o.value.clone(), defaults) {
            problems.push(SetProblem {
                setting: Some(o.setting.clone()),
                key: o.key.clone(),
                message,
                kind: SetProblemKind::Schema,
            });
        }
    }
    if !problems.is_empty() {
        return Err(ConfigError::Set { problems });
    }
    match serde_path_to_error::deserialize::<_, T>(table) {
        Ok(value) => Ok(value),
        Err(err) => {
            let key = err.path().to_string();
            let message = err.into_inner().message().trim().to_owned();
            let message = match message.split_once("expected struct ") {
                Some((before, _)) => format!("{before}expected a table"),
                None => message,
            };
            let culprit = overrides.iter().rev().find(|o| o.concerns(&key));
            match culprit {
                Some(o) => Err(ConfigError::Set {
                    problems: vec![SetProblem {
                        setting: Some(o.setting.clone()),
                        key: o.key.clone(),
                        message: if key == o.file_key() {
                            message
                        } else {
                            format!("{}: {message}", scoped(o, &key))
                        },
                        kind: SetProblemKind::Schema,
                    }],
                }),
                None => {
                    // Not an override's key: the file's own error, with its location.
                    parse_toml::<T>(path, text)?;
                    Err(ConfigError::Schema {
                        path: path.to_path_buf(),
                        location: None,
                        key,
                        message,
                    })
                }
            }
        }
    }
}

/// `key` (within the file) as the user writes it: with `scenario.` for a scenario override.
fn scoped(o: &Override, key: &str) -> String {
    if o.is_scenario() {
        format!("{SCENARIO_PREFIX}{key}")
    } else {
        key.to_owned()
    }
}

/// Turns the range problems of a file with overrides into [`ConfigError::Set`] when an
/// override set one of the keys; otherwise keeps `err` as it is.
fn attribute(err: ConfigError, overrides: &[&Override]) -> ConfigError {
    let ConfigError::Invalid { path, problems } = err else {
        return err;
    };
    let concerned = |key: &str| overrides.iter().rev().find(|o| o.concerns(key));
    if !problems.iter().any(|p| concerned(&p.key).is_some()) {
        return ConfigError::Invalid { path, problems };
    }
    let problems = problems
        .into_iter()
        .map(|p| match concerned(&p.key) {
            Some(o) => SetProblem {
                setting: Some(o.setting.clone()),
                key: scoped(o, &p.key),
                message: if p.key == o.file_key() && p.value == o.value_text() {
                    p.reason
                } else {
                    format!("{} = {}: {}", scoped(o, &p.key), p.value, p.reason)
                },
                kind: SetProblemKind::Range,
            },
            None => SetProblem {
                setting: None,
                key: p.key.clone(),
                message: format!("{}: {p}", path.display()),
                kind: SetProblemKind::Range,
            },
        })
        .collect();
    ConfigError::Set { problems }
}

impl Config {
    /// [`Config::load`] with `overrides` applied to the file's table before it is checked
    /// (module documentation). Scenario overrides are kept for [`Config::load_scenario`].
    pub fn load_with_overrides(
        path: impl AsRef<Path>,
        overrides: &[Override],
    ) -> Result<Self, ConfigError> {
        let path = path.as_ref();
        let text = read_text(path)?;
        Self::from_toml_with_overrides(&text, path, overrides)
    }

    /// As [`Config::load_with_overrides`] for `text`, the contents of the file `path`.
    pub fn from_toml_with_overrides(
        text: &str,
        path: &Path,
        overrides: &[Override],
    ) -> Result<Self, ConfigError> {
        let own: Vec<&Override> = overrides.iter().filter(|o| !o.is_scenario()).collect();
        let defaults = if own.is_empty() {
            None
        } else {
            toml::Table::try_from(Config::default()).ok()
        };
        let config: Self = deserialize_with(text, path, &own, defaults.as_ref())?;
        let mut config = config.finish(path).map_err(|err| attribute(err, &own))?;
        config.scenario_overrides = overrides
            .iter()
            .filter(|o| o.is_scenario())
            .cloned()
            .collect();
        Ok(config)
    }

    /// The `scenario.KEY` overrides [`Config::load_scenario`] applies.
    pub fn scenario_overrides(&self) -> &[Override] {
        &self.scenario_overrides
    }

    /// Drops the scenario overrides (e.g. after writing the overridden scenario to a file
    /// that `run.scenario` now names).
    pub fn clear_scenario_overrides(&mut self) {
        self.scenario_overrides.clear();
    }
}

impl Scenario {
    /// [`Scenario::from_toml`] with the `scenario.KEY` overrides of `overrides` applied
    /// (others are ignored).
    pub fn from_toml_with_overrides(
        text: &str,
        path: &Path,
        overrides: &[Override],
    ) -> Result<Self, ConfigError> {
        let own: Vec<&Override> = overrides.iter().filter(|o| o.is_scenario()).collect();
        let scenario: Self = deserialize_with(text, path, &own, None)?;
        scenario.finish(path).map_err(|err| attribute(err, &own))
    }
}
