//! Figures of a closed-loop run: current tracking, voltage limits, solver failures, compute
//! time, and per torque step of the scenario.
//!
//! Definitions (every cycle `k` of the run counts, spin-up included: the paper's figures
//! show the whole run, and during the first, 0 N*m segment the reference is the zero
//! current):
//!
//! - current error `e_k = |i_ref,k - i_true,k|` in A: the controller's MTPA reference of
//!   sample `k` against the plant's true current at the same instant `t_k`
//!   ([`CycleRecord::current_error_a`]); `rms_current_error_a = sqrt(mean e_k^2)`,
//!   `max_current_error_a = max e_k`;
//! - `hexagon_violations`: cycles whose commanded dq voltage lies outside the dq safety
//!   hexagon (authors-simulation §4.4) of the measured `u_dc`
//!   ([`CycleRecord::outside_safety_hexagon`]);
//! - `disk_violations`: cycles whose command exceeds the disk `u_dc/sqrt(3)` (the
//!   controller's `OUTSIDE_DISK` flag). Counted and reported: the NMPC meets the disk only
//!   through its linearisation (SCQP), so small transient excursions are expected (paper
//!   §IV); the inverter's SVM limits them;
//! - `qp_failures`: cycles whose controller sent its safe fallback (`SOLVER_FAILED`);
//! - `compute_us`: the controller's `feedback` + `prepare` wall-clock time per cycle, in us
//!   (log-linear histogram, at most 1.6 % relative error per percentile).
//!
//! Per step `i` of the scenario (segment `[t_i, t_i + segment_duration_s)`; a cycle
//! belongs to the segment its sampling instant falls in, with the scenario's own boundary
//! rule), with the tolerance band `b_i = band_fraction * max(|i_ref,i|, reference_floor_a)`:
//!
//! - `settling_time_s`: the time after `t_i` of the first cycle from which `e_k < b_i`
//!   holds to the end of the step; `null` if the step's last cycle is outside the band;
//! - `steady_error_a`: the mean `e_k` over the steady window, the last
//!   `steady_window_fraction` of the step's cycles;
//! - `reached`: `e_k < b_i` over the whole steady window;
//! - `voltage_saturated_fraction`: the fraction of the step's cycles with
//!   `|u_cmd| >= saturation_fraction * u_dc/sqrt(3)`.

use std::ops::Range;

use rsm_config::{ControllerKind, Scenario};
use rsm_ipc::LatencyHistogram;
use serde::Serialize;

use super::{CycleRecord, SimulationRun, controller_name};

/// Fraction of a segment before a boundary within which a sampling instant counts as on
/// the boundary (the rule of [`Scenario::torque_ref_at`]).
const BOUNDARY_TOLERANCE: f64 = 1e-9;

/// The thresholds of the definitions (module documentation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MetricsSettings {
    /// Tolerance band as a fraction of `|i_ref|`: 0.02 (the 2 %).
    pub band_fraction: f64,
    /// Smallest reference magnitude the band is relative to, in A: 1 A, so that a zero
    /// current reference (0 N*m) has the band 0.02 A instead of an empty one.
    pub reference_floor_a: f64,
    /// Steady window as a fraction of the step: 0.2 (the last 20 %).
    pub steady_window_fraction: f64,
    /// Voltage saturation threshold as a fraction of `u_dc/sqrt(3)`: 0.99.
    pub saturation_fraction: f64,
}

impl Default for MetricsSettings {
    fn default() -> Self {
        Self {
            band_fraction: 0.02,
            reference_floor_a: 1.0,
            steady_window_fraction: 0.2,
            saturation_fraction: 0.99,
        }
    }
}

impl MetricsSettings {
    /// The magnitude the band of a step with reference `i_ref_a` is relative to, in A.
    pub fn reference_scale_a(&self, i_ref_a: [f64; 2]) -> f64 {
        i_ref_a[0].hypot(i_ref_a[1]).max(self.reference_floor_a)
    }
}

/// Percentiles of the per-cycle compute time in us.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ComputeSummary {
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Largest.
    pub max: f64,
}

/// The figures of one torque step (module documentation).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StepMetrics {
    /// Start of the step in s.
    pub t_s: f64,
    /// Torque reference in N*m.
    pub torque_ref_nm: f64,
    /// Current reference (d, q) in A (the controller's, at the step's last cycle).
    pub i_ref_a: [f64; 2],
    /// Time after the step start from which the error stays in the band, in s.
    pub settling_time_s: Option<f64>,
    /// Mean current error over the steady window in A.
    pub steady_error_a: f64,
    /// Whether the error stays in the band over the steady window.
    pub reached: bool,
    /// Fraction of the step's cycles that are voltage-saturated.
    pub voltage_saturated_fraction: f64,
    /// The step's cycles (indices into the run's records).
    #[serde(skip)]
    pub cycles: Range<usize>,
    /// The tolerance band in A.
    #[serde(skip)]
    pub band_a: f64,
}

/// The figures of a run; serialises to exactly the `rsm-hil simulate --json` object.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunMetrics {
    /// The controller (`nmpc`, `pi`).
    pub controller: &'static str,
    /// The scenario's name.
    pub scenario: String,
    /// Cycles of the run.
    pub cycles: u64,
    /// RMS of the current error over the run in A.
    pub rms_current_error_a: f64,
    /// Largest current error of the run in A.
    pub max_current_error_a: f64,
    /// Cycles with the command outside the dq safety hexagon.
    pub hexagon_violations: u64,
    /// Cycles with the command outside the disk `u_dc/sqrt(3)`.
    pub disk_violations: u64,
    /// Cycles with the controller's safe fallback.
    pub qp_failures: u64,
    /// Compute time per cycle.
    pub compute_us: ComputeSummary,
    /// Per torque step.
    pub steps: Vec<StepMetrics>,
    /// Cycles whose reference the SVM limited to the inverter hexagon (not in the JSON).
    #[serde(skip)]
    pub inverter_hexagon_limited: u64,
}

impl SimulationRun {
    /// The run's figures.
    pub fn metrics(&self, settings: &MetricsSettings) -> RunMetrics {
        evaluate(self.controller, &self.scenario, &self.records, settings)
    }
}

/// The figures of `records` (cycles `k = 0, 1, ...` of `controller` running `scenario`).
pub fn evaluate(
    controller: ControllerKind,
    scenario: &Scenario,
    records: &[CycleRecord],
    settings: &MetricsSettings,
) -> RunMetrics {
    let mut compute = LatencyHistogram::new();
    let mut sum_sq = 0.0;
    let mut max_error: f64 = 0.0;
    let (mut hexagon, mut disk, mut failures, mut limited) = (0, 0, 0, 0);
    for r in records {
        let e = r.current_error_a();
        sum_sq += e * e;
        max_error = max_error.max(e);
        hexagon += u64::from(r.outside_safety_hexagon());
        disk += u64::from(r.outside_disk());
        failures += u64::from(r.solver_failed());
        limited += u64::from(r.inverter_hexagon_limited());
        compute.record(r.compute_ns());
    }
    let us = |ns: u64| ns as f64 / 1e3;
    RunMetrics {
        controller: controller_name(controller),
        scenario: scenario.name.clone(),
        cycles: records.len() as u64,
        rms_current_error_a: if records.is_empty() {
            0.0
        } else {
            (sum_sq / records.len() as f64).sqrt()
        },
        max_current_error_a: max_error,
        hexagon_violations: hexagon,
        disk_violations: disk,
        qp_failures: failures,
        compute_us: ComputeSummary {
            p50: us(compute.percentile_ns(0.5)),
            p99: us(compute.percentile_ns(0.99)),
            max: us(compute.max_ns()),
        },
        steps: step_ranges(scenario, records)
            .into_iter()
            .filter_map(|(t_s, torque_ref_nm, cycles)| {
                step_metrics(t_s, torque_ref_nm, cycles, records, settings)
            })
            .collect(),
        inverter_hexagon_limited: limited,
    }
}

/// Per segment of `scenario`: its start, torque and the range of `records` in it.
fn step_ranges(scenario: &Scenario, records: &[CycleRecord]) -> Vec<(f64, f64, Range<usize>)> {
    let segment_s = scenario.segment_duration_s;
    let first_at = |t_s: f64| {
        let threshold = t_s - BOUNDARY_TOLERANCE * segment_s;
        records.partition_point(|r| r.t_s() < threshold)
    };
    scenario
        .torque_steps_nm
        .iter()
        .enumerate()
        .map(|(i, &torque)| {
            let start_s = scenario.start_time_s + i as f64 * segment_s;
            let end_s = scenario.start_time_s + (i + 1) as f64 * segment_s;
            (start_s, torque, first_at(start_s)..first_at(end_s))
        })
        .collect()
}

/// The figures of the step starting at `t_s` over `records[cycles]`; `None` if it has no
/// cycles.
fn step_metrics(
    t_s: f64,
    torque_ref_nm: f64,
    cycles: Range<usize>,
    records: &[CycleRecord],
    settings: &MetricsSettings,
) -> Option<StepMetrics> {
    let step = records.get(cycles.clone())?;
    let last = step.last()?;
    let i_ref_a = last.state.i_ref_dq_a;
    let band_a = settings.band_fraction * settings.reference_scale_a(i_ref_a);
    let len = step.len();
    let window = ((settings.steady_window_fraction * len as f64).ceil() as usize).clamp(1, len);
    // Strictly inside; a NaN error is outside.
    let in_band = |r: &CycleRecord| r.current_error_a() < band_a;
    // First cycle from which every error is inside the band.
    let settled_from = step.iter().rposition(|r| !in_band(r)).map_or(0, |j| j + 1);
    let settling_time_s = step.get(settled_from).map(|r| r.t_s() - t_s);
    let steady = &step[len - window..];
    let steady_error_a =
        steady.iter().map(CycleRecord::current_error_a).sum::<f64>() / window as f64;
    let saturated = step
        .iter()
        .filter(|r| r.voltage_saturated(settings.saturation_fraction))
        .count();
    Some(StepMetrics {
        t_s,
        torque_ref_nm,
        i_ref_a,
        settling_time_s,
        steady_error_a,
        reached: settled_from <= len - window,
        voltage_saturated_fraction: saturated as f64 / len as f64,
        cycles,
        band_a,
    })
}
