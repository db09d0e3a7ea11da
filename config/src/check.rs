//! Range validation after parsing: collects every problem with its full dotted key.

use std::fmt::Display;

use crate::error::Problem;

/// Collects the problems of one file.
#[derive(Debug, Default)]
pub(crate) struct Checker {
    problems: Vec<Problem>,
}

impl Checker {
    /// A view that prefixes every key with `prefix` (a dotted section path, e.g. `plant.dc_link`).
    pub(crate) fn section<'c>(&'c mut self, prefix: &'c str) -> Section<'c> {
        Section {
            checker: self,
            prefix,
        }
    }

    /// The problems found so far.
    pub(crate) fn into_problems(self) -> Vec<Problem> {
        self.problems
    }
}

/// The keys of one section.
pub(crate) struct Section<'c> {
    checker: &'c mut Checker,
    prefix: &'c str,
}

impl Section<'_> {
    fn key(&self, name: &str) -> String {
        if self.prefix.is_empty() {
            name.to_owned()
        } else {
            format!("{}.{name}", self.prefix)
        }
    }

    /// Records a problem with key `name` (relative to the section).
    pub(crate) fn problem(&mut self, name: &str, value: impl Display, reason: impl Into<String>) {
        let key = self.key(name);
        self.checker.problems.push(Problem {
            key,
            value: value.to_string(),
            reason: reason.into(),
        });
    }

    /// `lo <= value <= hi`, finite.
    pub(crate) fn range(&mut self, name: &str, value: f64, lo: f64, hi: f64) {
        if !value.is_finite() {
            self.problem(name, fmt_f64(value), "must be a finite number");
        } else if !(lo..=hi).contains(&value) {
            self.problem(name, fmt_f64(value), format!("must be in [{lo}, {hi}]"));
        }
    }

    /// `0 < value <= hi`, finite.
    pub(crate) fn positive(&mut self, name: &str, value: f64, hi: f64) {
        if !value.is_finite() {
            self.problem(name, fmt_f64(value), "must be a finite number");
        } else if value <= 0.0 {
            self.problem(name, fmt_f64(value), "must be > 0");
        } else if value > hi {
            self.problem(name, fmt_f64(value), format!("must be <= {hi}"));
        }
    }

    /// `0 <= value <= hi`, finite.
    pub(crate) fn non_negative(&mut self, name: &str, value: f64, hi: f64) {
        if !value.is_finite() {
            self.problem(name, fmt_f64(value), "must be a finite number");
        } else if value < 0.0 {
            self.problem(name, fmt_f64(value), "must be >= 0");
        } else if value > hi {
            self.problem(name, fmt_f64(value), format!("must be <= {hi}"));
        }
    }

    /// [`Self::positive`] for each element, keyed `name[i]`.
    pub(crate) fn positive_each(&mut self, name: &str, values: &[f64], hi: f64) {
        for (i, &value) in values.iter().enumerate() {
            self.positive(&format!("{name}[{i}]"), value, hi);
        }
    }

    /// [`Self::range`] for each element, keyed `name[i]`.
    pub(crate) fn range_each(&mut self, name: &str, values: &[f64], lo: f64, hi: f64) {
        for (i, &value) in values.iter().enumerate() {
            self.range(&format!("{name}[{i}]"), value, lo, hi);
        }
    }

    /// `lo <= value <= hi` for an integer.
    pub(crate) fn int_range(&mut self, name: &str, value: u64, lo: u64, hi: u64) {
        if !(lo..=hi).contains(&value) {
            self.problem(name, value, format!("must be in {lo}..={hi}"));
        }
    }
}

/// An f64 as TOML writes it (`nan`, `inf`, `-inf`, `0`, `1e-5`).
pub(crate) fn fmt_f64(value: f64) -> String {
    if value.is_nan() {
        "nan".to_owned()
    } else if value.is_infinite() {
        if value > 0.0 { "inf" } else { "-inf" }.to_owned()
    } else {
        format!("{value}")
    }
}
