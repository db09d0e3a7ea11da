//! The one error type of this crate: every message names the file, the key (full dotted
//! path) and the reason.

use std::fmt;
use std::path::PathBuf;

/// One value that failed validation: `key = value: reason`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Problem {
    /// Full dotted key, e.g. `plant.dc_link.capacitance_f` or `controller.ekf.process_noise_diag[2]`.
    pub key: String,
    /// The offending value as written in TOML-like notation.
    pub value: String,
    /// Why it is rejected, e.g. `must be > 0`.
    pub reason: String,
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} = {}: {}", self.key, self.value, self.reason)
    }
}

/// A line and column (both from 1) in a TOML file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Location {
    /// Line number, from 1.
    pub line: usize,
    /// Column number in characters, from 1.
    pub column: usize,
}

impl Location {
    /// The location of byte offset `offset` in `text`.
    pub fn of_offset(text: &str, offset: usize) -> Self {
        let before = text.get(..offset).unwrap_or(text);
        let line = before.matches('\n').count() + 1;
        let line_start = before.rfind('\n').map_or(0, |i| i + 1);
        let column = before.get(line_start..).map_or(0, |s| s.chars().count()) + 1;
        Self { line, column }
    }
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "line {}, column {}", self.line, self.column)
    }
}

/// What kind of problem a [`SetProblem`] is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SetProblemKind {
    /// Not `KEY=VALUE`, a bad key or a value that is not TOML.
    Malformed,
    /// A key the schema does not have, or a value of the wrong type.
    Schema,
    /// A value out of its range or inconsistent with another.
    Range,
}

/// One problem of a configuration or scenario with `--set` overrides.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SetProblem {
    /// The `KEY=VALUE` setting that caused it, `None` for a problem of the file's own keys.
    pub setting: Option<String>,
    /// Full dotted key (`scenario.KEY` for a scenario key).
    pub key: String,
    /// The reason (for a file's problem: the whole message with the file's name).
    pub message: String,
    /// Malformed, schema or range.
    pub kind: SetProblemKind,
}

impl fmt::Display for SetProblem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.setting {
            Some(setting) => write!(f, "--set {setting}: {}", self.message),
            None => f.write_str(&self.message),
        }
    }
}

/// Loading a configuration or scenario file failed.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read (missing, permissions, not UTF-8).
    #[error("{}: cannot read file: {reason}", path.display())]
    Read {
        /// The file as the user named it.
        path: PathBuf,
        /// The operating system's reason.
        reason: std::io::Error,
    },
    /// The file is not valid TOML.
    #[error("{}: {}TOML syntax error: {message}", path.display(), fmt_location(location))]
    Syntax {
        /// The file as the user named it.
        path: PathBuf,
        /// Where the parser stopped, when known.
        location: Option<Location>,
        /// The parser's message.
        message: String,
    },
    /// Valid TOML that does not fit the schema: unknown key, wrong type, missing key,
    /// unknown enum variant, wrong array length.
    #[error("{}: {}{key}: {message}", path.display(), fmt_location(location))]
    Schema {
        /// The file as the user named it.
        path: PathBuf,
        /// Where in the file, when known.
        location: Option<Location>,
        /// Full dotted key of the offending entry.
        key: String,
        /// What does not fit.
        message: String,
    },
    /// Values out of their documented range, or inconsistent with each other.
    #[error("{}", fmt_problems(path, problems))]
    Invalid {
        /// The file as the user named it.
        path: PathBuf,
        /// Every problem found (at least one).
        problems: Vec<Problem>,
    },
    /// A configuration or scenario with `--set` overrides has problems, at least one of
    /// them at a key an override set: `--set KEY=VALUE: reason`, one line each.
    #[error("{}", problems.iter().map(ToString::to_string).collect::<Vec<_>>().join("\n"))]
    Set {
        /// Every problem found (at least one).
        problems: Vec<SetProblem>,
    },
    /// A scenario named by name was not found in the scenario directory.
    #[error("scenario `{name}` not found: {}: cannot read file: {reason}", path.display())]
    ScenarioNotFound {
        /// The scenario name as given.
        name: String,
        /// The file it was looked for.
        path: PathBuf,
        /// The operating system's reason.
        reason: std::io::Error,
    },
}

fn fmt_location(location: &Option<Location>) -> String {
    location.map_or_else(String::new, |l| format!("{l}: "))
}

fn fmt_problems(path: &std::path::Path, problems: &[Problem]) -> String {
    problems
        .iter()
        .map(|p| format!("{}: {p}", path.display()))
        .collect::<Vec<_>>()
        .join("\n")
}
