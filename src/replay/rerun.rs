//! Re-running a controller against a recording's inputs and comparing its outputs with the
//! recorded ones.
//!
//! The recorded measurements are taken in `seq` order; each one the live controller
//! answered (it has a recorded [`Actuation`]) goes, with the recorded setpoint of the same
//! `seq`, through [`CurrentController::feedback`] and then
//! [`CurrentController::prepare`], exactly as the live controller calls them (actuation k
//! is sent between the two; eq. 11: it is applied over period k+1). The re-run's actuation
//! and controller state are compared with the recorded ones field by field
//! ([`super::fields`]): bit equality for "identical", and per field the largest and the
//! RMS absolute difference.
//!
//! A measurement without a recorded actuation (a realtime controller that skipped it, or
//! a recording cut before the answer) is not fed: the controller never saw it either. A
//! measurement whose setpoint of the same `seq` is missing gets the latest earlier setpoint
//! (the live controller holds the newest one it has); both are counted.

use std::collections::BTreeMap;

use rsm_controller::CurrentController;
use rsm_ipc::{Actuation, ControllerState, Measurement, Setpoint};
use rsm_recordings::Recording;
use serde::Serialize;

use super::fields::{ACTUATION_FIELDS, Field, STATE_FIELDS};

/// The first compared number that differs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Divergence {
    /// The `seq` of the measurement whose answer differs.
    pub cycle: u64,
    /// The field ([`super::fields`] names).
    pub field: &'static str,
    /// The recorded value.
    pub recorded: f64,
    /// The re-run's value.
    pub rerun: f64,
}

/// Differences of one field over the compared cycles (`rerun - recorded`, as numbers).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct FieldDiff {
    /// Largest absolute difference.
    pub max_abs: f64,
    /// Root mean square of the difference.
    pub rms: f64,
    /// Cycles whose bits differ.
    pub differing_cycles: u64,
}

/// What a re-run found.
#[derive(Debug, Clone, PartialEq)]
pub struct RerunReport {
    /// Cycles fed through the controller and compared.
    pub cycles: u64,
    /// Every compared number has the recorded bits.
    pub identical: bool,
    /// The first difference in cycle order (fields in [`super::fields`] order), if any.
    pub first_divergence: Option<Divergence>,
    /// Per field, by name.
    pub diffs: BTreeMap<&'static str, FieldDiff>,
    /// Measurements without a recorded actuation, not fed.
    pub unanswered_measurements: u64,
    /// Fed measurements whose setpoint of the same `seq` was missing.
    pub missing_setpoints: u64,
    /// Compared cycles whose recorded controller state was missing (only the actuation was
    /// compared).
    pub missing_states: u64,
}

/// Accumulates the differences of one field.
#[derive(Debug, Clone, Copy, Default)]
struct Accumulator {
    max_abs: f64,
    sum_sq: f64,
    count: u64,
    differing: u64,
}

/// The comparison in progress.
#[derive(Debug, Default)]
struct Comparison {
    acc: BTreeMap<&'static str, Accumulator>,
    first: Option<Divergence>,
}

impl Comparison {
    fn compare<T>(&mut self, cycle: u64, fields: &[Field<T>], recorded: &T, rerun: &T) {
        for field in fields {
            let (r, n) = ((field.get)(recorded), (field.get)(rerun));
            let acc = self.acc.entry(field.name).or_default();
            acc.count += 1;
            if r.bits() != n.bits() {
                let diff = (n.as_f64() - r.as_f64()).abs();
                // NaN on one side only: an infinite difference.
                let diff = if diff.is_nan() { f64::INFINITY } else { diff };
                acc.differing += 1;
                acc.max_abs = acc.max_abs.max(diff);
                acc.sum_sq += diff * diff;
                if self.first.is_none() {
                    self.first = Some(Divergence {
                        cycle,
                        field: field.name,
                        recorded: r.as_f64(),
                        rerun: n.as_f64(),
                    });
                }
            }
        }
    }
}

/// Feeds the recorded inputs of `recording` through `controller` (from its current state;
/// build it fresh or [`CurrentController::reset`] it) and compares (module documentation).
pub fn rerun(recording: &Recording, controller: &mut impl CurrentController) -> RerunReport {
    rerun_with_progress(recording, controller, &mut |_, _| {})
}

/// Cycles between two calls of a re-run's progress callback.
pub const RERUN_PROGRESS_CYCLES: u64 = 1000;

/// [`rerun`], calling `on_progress(measurements done, measurements)` every
/// [`RERUN_PROGRESS_CYCLES`] measurements and at the end (the status line of `rsm-hil replay
/// --rerun`).
pub fn rerun_with_progress(
    recording: &Recording,
    controller: &mut impl CurrentController,
    on_progress: &mut dyn FnMut(u64, u64),
) -> RerunReport {
    let mut measurements: Vec<Measurement> = recording.samples::<Measurement>().collect();
    measurements.sort_by_key(|m| m.seq);
    let setpoints: BTreeMap<u64, Setpoint> = recording
        .samples::<Setpoint>()
        .map(|s| (s.seq, s))
        .collect();
    let actuations: BTreeMap<u64, Actuation> = recording
        .samples::<Actuation>()
        .map(|a| (a.seq, a))
        .collect();
    let states: BTreeMap<u64, ControllerState> = recording
        .samples::<ControllerState>()
        .map(|s| (s.seq, s))
        .collect();

    let mut comparison = Comparison::default();
    let mut report = RerunReport {
        cycles: 0,
        identical: true,
        first_divergence: None,
        diffs: BTreeMap::new(),
        unanswered_measurements: 0,
        missing_setpoints: 0,
        missing_states: 0,
    };
    let total = measurements.len() as u64;
    for (done, measurement) in (0_u64..).zip(&measurements) {
        if done.is_multiple_of(RERUN_PROGRESS_CYCLES) {
            on_progress(done, total);
        }
        let Some(recorded_actuation) = actuations.get(&measurement.seq) else {
            report.unanswered_measurements += 1;
            continue;
        };
        let setpoint = match setpoints.get(&measurement.seq) {
            Some(s) => *s,
            None => {
                report.missing_setpoints += 1;
                setpoints
                    .range(..measurement.seq)
                    .next_back()
                    .map_or_else(Setpoint::default, |(_, s)| *s)
            }
        };
        let (actuation, state) = controller.feedback(measurement, &setpoint);
        controller.prepare();
        report.cycles += 1;
        comparison.compare(
            measurement.seq,
            &ACTUATION_FIELDS,
            recorded_actuation,
            &actuation,
        );
        match states.get(&measurement.seq) {
            Some(recorded_state) => {
                comparison.compare(measurement.seq, &STATE_FIELDS, recorded_state, &state);
            }
            None => report.missing_states += 1,
        }
    }
    on_progress(total, total);
    report.first_divergence = comparison.first;
    report.identical = comparison.first.is_none();
    report.diffs = comparison
        .acc
        .into_iter()
        .map(|(name, acc)| {
            let rms = if acc.count == 0 {
                0.0
            } else {
                (acc.sum_sq / acc.count as f64).sqrt()
            };
            (
                name,
                FieldDiff {
                    max_abs: acc.max_abs,
                    rms,
                    differing_cycles: acc.differing,
                },
            )
        })
        .collect();
    report
}

/// The `--json` form of a [`RerunReport`]:
/// `{"cycles", "identical", "first_divergence", "max_abs_diff": {field: value}, ...}`.
#[derive(Debug, Serialize)]
pub struct RerunJson<'r> {
    /// [`RerunReport::cycles`].
    pub cycles: u64,
    /// [`RerunReport::identical`].
    pub identical: bool,
    /// [`RerunReport::first_divergence`].
    pub first_divergence: Option<Divergence>,
    /// Per field, the largest absolute difference.
    pub max_abs_diff: BTreeMap<&'static str, f64>,
    /// Per field, the RMS difference.
    pub rms_diff: BTreeMap<&'static str, f64>,
    /// [`RerunReport::unanswered_measurements`].
    pub unanswered_measurements: u64,
    /// [`RerunReport::missing_setpoints`].
    pub missing_setpoints: u64,
    /// [`RerunReport::missing_states`].
    pub missing_states: u64,
    /// The reader's warnings about the recording.
    pub warnings: &'r [String],
}

impl RerunReport {
    /// The `--json` form, with the reader's `warnings`.
    pub fn to_json<'r>(&self, warnings: &'r [String]) -> RerunJson<'r> {
        RerunJson {
            cycles: self.cycles,
            identical: self.identical,
            first_divergence: self.first_divergence,
            max_abs_diff: self.diffs.iter().map(|(k, d)| (*k, d.max_abs)).collect(),
            rms_diff: self.diffs.iter().map(|(k, d)| (*k, d.rms)).collect(),
            unanswered_measurements: self.unanswered_measurements,
            missing_setpoints: self.missing_setpoints,
            missing_states: self.missing_states,
            warnings,
        }
    }
}
