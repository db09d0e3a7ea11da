//! The series a report draws and the summary it writes, taken from a recording.
//!
//! Time axis: `t = seq * T_s` with `T_s = 1 / run.rate_hz` of the stored configuration
//! (the plant's sampling instant of period `seq`); streams are joined by `seq`.
//!
//! Summary (the metrics of `rsm-hil run --json`, computed from the file by the recorder's
//! own [`RunStats`]):
//! - `cycles`: `CycleTiming` records (cycles closed by the deadline monitor), or the
//!   measurements when the recording has no `CycleTiming` stream;
//! - `deadline_misses`: cycles flagged `DEADLINE_MISSED` (`null` without `CycleTiming`);
//! - `turnaround_us`: p50/p99/p99.9/max of `turnaround_ns` of the cycles whose actuation
//!   arrived ([`rsm_ipc::LatencyHistogram`], `null` without `CycleTiming`);
//! - `rms_current_error_a`: RMS over the cycles of `|i_ref,k - i_k|`, the controller's
//!   current reference of sample k against the plant's true current at the same instant
//!   (`PlantTruth`; the measured current when the recording has no `PlantTruth`).

use std::collections::BTreeMap;
use std::path::Path;

use rsm_config::{Config, ControllerKind};
use rsm_inverter::disk_radius_v;
use rsm_ipc::{ControllerState, CycleTiming, Measurement, PlantTruth, Setpoint};
use rsm_recordings::Recording;
use serde::Serialize;

use crate::hil::recorder::{PercentilesUs, RunStats};

/// A series: `(t_s, value)` points in `seq` order.
pub type Series = Vec<(f64, f64)>;

/// Everything a report draws of one recording.
#[derive(Debug, Clone, Default)]
pub struct RunSeries {
    /// Title of the run's column: controller and file name.
    pub title: String,
    /// The turnaround budget in us (`run.deadline_budget_s`).
    pub budget_us: f64,
    /// Current references i_d*, i_q* in A.
    pub i_ref_a: [Series; 2],
    /// Currents i_d, i_q in A (true, or measured without `PlantTruth`).
    pub i_a: [Series; 2],
    /// Whether [`RunSeries::i_a`] is the plant's true current.
    pub i_is_true: bool,
    /// Magnitude of the commanded voltage |u_ref| in V.
    pub u_ref_abs_v: Series,
    /// The voltage limit u_dc/sqrt(3) in V (of the measured DC-link voltage).
    pub u_limit_v: Series,
    /// Turnaround per cycle in us (cycles whose actuation arrived).
    pub turnaround_us: Series,
    /// RSM torque reference in N*m.
    pub torque_ref_nm: Series,
    /// RSM torque (true) in N*m.
    pub torque_nm: Series,
    /// Mechanical speed in rad/s (true, or measured).
    pub speed_rad_s: Series,
    /// DC-link voltage in V (true, or measured).
    pub u_dc_v: Series,
}

/// `summary.json` of one recording (module documentation).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// Cycles.
    pub cycles: u64,
    /// Deadline misses (`None` without `CycleTiming`).
    pub deadline_misses: Option<u64>,
    /// Turnaround percentiles (`None` without `CycleTiming`).
    pub turnaround_us: Option<PercentilesUs>,
    /// RMS current error in A (`None` without controller states).
    pub rms_current_error_a: Option<f64>,
    /// The recording.
    pub recording: String,
    /// The controller of the stored configuration (`nmpc`, `pi`), if known.
    pub controller: Option<&'static str>,
    /// Whether the current error is against the true current (else the measured one).
    pub current_error_against_true_current: bool,
    /// The reader's warnings about the recording.
    pub warnings: Vec<String>,
}

/// What the report needs of the stored configuration: read without checking the files it
/// names (a report draws what the file holds, on any machine).
#[derive(Debug, Clone, Copy)]
struct RunFacts {
    period_s: f64,
    budget_s: f64,
    controller: Option<ControllerKind>,
}

fn run_facts(recording: &Recording) -> RunFacts {
    let config = recording
        .config_toml
        .as_deref()
        .and_then(|text| toml::from_str::<Config>(text).ok());
    let defaults = Config::default();
    let run = config.as_ref().map_or(&defaults.run, |c| &c.run);
    RunFacts {
        period_s: run.period_s(),
        budget_s: run.deadline_budget_s,
        controller: config.as_ref().map(|c| c.controller.kind),
    }
}

fn by_seq<T>(items: impl Iterator<Item = T>, seq: impl Fn(&T) -> u64) -> BTreeMap<u64, T> {
    items.map(|x| (seq(&x), x)).collect()
}

/// The series and the summary of `recording` read from `path`.
pub fn extract(path: &Path, recording: &Recording, warnings: &[String]) -> (RunSeries, Summary) {
    let facts = run_facts(recording);
    let t = |seq: u64| seq as f64 * facts.period_s;
    let states = by_seq(recording.samples::<ControllerState>(), |s| s.seq);
    let truths = by_seq(recording.samples::<PlantTruth>(), |s| s.seq);
    let measurements = by_seq(recording.samples::<Measurement>(), |s| s.seq);
    let setpoints = by_seq(recording.samples::<Setpoint>(), |s| s.seq);
    let timings: Vec<CycleTiming> = recording.samples::<CycleTiming>().collect();

    let controller = facts.controller.map(crate::simulation::controller_name);
    let file_name = path.file_name().map_or_else(
        || path.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    let mut series = RunSeries {
        title: match controller {
            Some(c) => format!("{} ({file_name})", c.to_uppercase()),
            None => file_name,
        },
        budget_us: facts.budget_s * 1e6,
        i_is_true: !truths.is_empty(),
        ..RunSeries::default()
    };
    let mut stats = RunStats::new();
    for (&seq, state) in &states {
        let x = t(seq);
        let i = match truths.get(&seq) {
            Some(truth) => Some(truth.i_dq_a),
            None if truths.is_empty() => Some(state.i_meas_dq_a),
            None => None,
        };
        for axis in 0..2 {
            series.i_ref_a[axis].push((x, state.i_ref_dq_a[axis]));
            if let Some(i) = i {
                series.i_a[axis].push((x, i[axis]));
            }
        }
        stats.current_reference(seq, state.i_ref_dq_a);
        if let Some(i) = i {
            stats.current(seq, i);
        }
        series
            .u_ref_abs_v
            .push((x, state.u_cmd_dq_v[0].hypot(state.u_cmd_dq_v[1])));
        series.u_limit_v.push((x, disk_radius_v(state.u_dc_v)));
    }
    for (&seq, setpoint) in &setpoints {
        series.torque_ref_nm.push((t(seq), setpoint.torque_ref_nm));
    }
    if truths.is_empty() {
        for (&seq, m) in &measurements {
            series.speed_rad_s.push((t(seq), m.omega_m_rad_s));
            series.u_dc_v.push((t(seq), m.u_dc_v));
        }
    } else {
        for (&seq, truth) in &truths {
            series.torque_nm.push((t(seq), truth.torque_rsm_nm));
            series.speed_rad_s.push((t(seq), truth.omega_m_rad_s));
            series.u_dc_v.push((t(seq), truth.u_dc_v));
        }
    }

    for timing in &timings {
        stats.timing(timing);
        if timing.t_act_rx_ns != 0 {
            series
                .turnaround_us
                .push((t(timing.seq), timing.turnaround_ns as f64 * 1e-3));
        }
    }
    let answered = stats.answered_cycles() > 0;
    let with_error = stats.current_error_count() > 0;
    let run = stats.finish();
    let summary = Summary {
        cycles: if timings.is_empty() {
            measurements.len() as u64
        } else {
            timings.len() as u64
        },
        deadline_misses: (!timings.is_empty()).then_some(run.deadline_misses),
        turnaround_us: answered.then_some(run.turnaround_us),
        rms_current_error_a: with_error.then_some(run.rms_current_error_a),
        recording: path.display().to_string(),
        controller,
        current_error_against_true_current: !truths.is_empty(),
        warnings: warnings.to_vec(),
    };
    (series, summary)
}
