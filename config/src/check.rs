//! Range validation after parsing: collects every problem with its full dotted key.

use std::fmt::Display;

use crate::error::Problem;
use crate::range::{IntRange, RealRange};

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

    /// Records a problem whose key is already complete.
    pub(crate) fn push(&mut self, problem: Problem) {
        self.checker.problems.push(problem);
    }

    /// `value` in `range` (see [`RealRange`]), else a problem with its reason.
    pub(crate) fn real(&mut self, name: &str, value: f64, range: RealRange) {
        if let Err(reason) = range.check(value) {
            self.problem(name, fmt_f64(value), reason);
        }
    }

    /// `lo <= value <= hi`, finite.
    pub(crate) fn range(&mut self, name: &str, value: f64, lo: f64, hi: f64) {
        self.real(name, value, RealRange::Closed { min: lo, max: hi });
    }

    /// `0 < value <= hi`, finite.
    pub(crate) fn positive(&mut self, name: &str, value: f64, hi: f64) {
        self.real(name, value, RealRange::Positive { max: hi });
    }

    /// `0 <= value <= hi`, finite.
    pub(crate) fn non_negative(&mut self, name: &str, value: f64, hi: f64) {
        self.real(name, value, RealRange::NonNegative { max: hi });
    }

    /// [`Self::real`] for each element, keyed `name[i]`.
    pub(crate) fn real_each(&mut self, name: &str, values: &[f64], range: RealRange) {
        for (i, &value) in values.iter().enumerate() {
            self.real(&format!("{name}[{i}]"), value, range);
        }
    }

    /// [`Self::range`] for each element, keyed `name[i]`.
    pub(crate) fn range_each(&mut self, name: &str, values: &[f64], lo: f64, hi: f64) {
        for (i, &value) in values.iter().enumerate() {
            self.range(&format!("{name}[{i}]"), value, lo, hi);
        }
    }

    /// `value` in `range` (see [`IntRange`]), else a problem with its reason.
    pub(crate) fn integer(&mut self, name: &str, value: u64, range: IntRange) {
        if let Err(reason) = range.check(value) {
            self.problem(name, value, reason);
        }
    }

    /// `lo <= value <= hi` for an integer.
    pub(crate) fn int_range(&mut self, name: &str, value: u64, lo: u64, hi: u64) {
        self.integer(name, value, IntRange::new(lo, hi));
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
