//! The run figures of `rsm_hil::simulation::metrics` on hand-made records whose expected
//! values follow from the definitions: step segmentation, settling time, steady error,
//! reached, saturation fraction, violation counts, RMS/max, and the JSON shape.

mod simulate_support;

use rsm_config::ControllerKind;
use rsm_hil::simulation::{CycleRecord, MetricsSettings, evaluate, setpoint_at};
use rsm_ipc::{Actuation, ControllerState, Measurement, PlantTruth, actuation_status};
use simulate_support::custom_scenario;

const T_S: f64 = 250e-6;
const U_DC_V: f64 = 556.0;
/// Cycles per 10 ms segment.
const SEGMENT: usize = 40;

/// Record `k` with reference `i_ref`, true current `i_ref + (error, 0)`, command `u_cmd`.
fn record(k: u64, i_ref: [f64; 2], error_a: f64, u_cmd: [f64; 2], status: u64) -> CycleRecord {
    CycleRecord {
        measurement: Measurement {
            seq: k,
            ..Measurement::default()
        },
        setpoint: Default::default(),
        actuation: Actuation {
            seq: k,
            status,
            ..Actuation::default()
        },
        state: ControllerState {
            seq: k,
            i_ref_dq_a: i_ref,
            u_cmd_dq_v: u_cmd,
            u_dc_v: U_DC_V,
            ..ControllerState::default()
        },
        truth: PlantTruth {
            seq: k,
            t_s: k as f64 * T_S,
            i_dq_a: [i_ref[0] + error_a, i_ref[1]],
            ..PlantTruth::default()
        },
        feedback_call_ns: 1_000 + k,
        prepare_call_ns: 500,
    }
}

/// Two 10 ms steps: 0 N*m (i_ref = 0), then 29 N*m with |i_ref| = 20 A (band 0.4 A).
fn records(
    error_of: impl Fn(usize) -> f64,
    u_cmd_of: impl Fn(usize) -> [f64; 2],
) -> Vec<CycleRecord> {
    (0..2 * SEGMENT)
        .map(|k| {
            let i_ref = if k < SEGMENT {
                [0.0, 0.0]
            } else {
                [12.0, 16.0]
            };
            record(k as u64, i_ref, error_of(k), u_cmd_of(k), 0)
        })
        .collect()
}

#[test]
fn steps_follow_the_scenario_segments() {
    let scenario = custom_scenario("two", 157.0, 0.01, &[0.0, 29.0]);
    let recs = records(|_| 0.0, |_| [0.0, 0.0]);
    let m = evaluate(
        ControllerKind::Nmpc,
        &scenario,
        &recs,
        &MetricsSettings::default(),
    );
    assert_eq!(m.steps.len(), 2);
    assert_eq!(m.steps[0].cycles, 0..SEGMENT);
    assert_eq!(m.steps[1].cycles, SEGMENT..2 * SEGMENT);
    for step in &m.steps {
        for r in &recs[step.cycles.clone()] {
            assert_eq!(scenario.torque_ref_at(r.t_s()), step.torque_ref_nm);
            let setpoint = setpoint_at(&scenario, r.measurement.seq, T_S);
            assert_eq!(setpoint.torque_ref_nm, step.torque_ref_nm);
        }
    }
    assert_eq!(m.steps[1].t_s, 0.01);
    assert_eq!(m.steps[1].i_ref_a, [12.0, 16.0]);
    assert_eq!(m.steps[1].band_a, 0.4);
    // The zero reference uses the 1 A floor.
    assert_eq!(m.steps[0].band_a, 0.02);
}

#[test]
fn settling_time_steady_error_and_reached() {
    let scenario = custom_scenario("two", 157.0, 0.01, &[0.0, 29.0]);
    let settings = MetricsSettings::default();
    // Step 2: 5 A error for its first 10 cycles, then 0.1 A.
    let settle = |k: usize| match k {
        k if k < SEGMENT => 0.0,
        k if k < SEGMENT + 10 => 5.0,
        _ => 0.1,
    };
    let m = evaluate(
        ControllerKind::Pi,
        &scenario,
        &records(settle, |_| [0.0; 2]),
        &settings,
    );
    let s = &m.steps[1];
    let settling_s = s.settling_time_s.expect("settles");
    assert!((settling_s - 10.0 * T_S).abs() < 1e-15, "{settling_s}");
    assert!(s.reached);
    assert!((s.steady_error_a - 0.1).abs() < 1e-12);
    // Step 1: no error at all: settled from its first cycle.
    assert_eq!(m.steps[0].settling_time_s, Some(0.0));
    assert!(m.steps[0].reached);

    // Outside the band at the step's last cycle: never settles.
    let last_out = |k: usize| if k == 2 * SEGMENT - 1 { 0.5 } else { 0.0 };
    let m = evaluate(
        ControllerKind::Pi,
        &scenario,
        &records(last_out, |_| [0.0; 2]),
        &settings,
    );
    assert_eq!(m.steps[1].settling_time_s, None);
    assert!(!m.steps[1].reached);
    assert!((m.steps[1].steady_error_a - 0.5 / 8.0).abs() < 1e-12);

    // Out of the band inside the steady window (the last 8 of 40 cycles): settles later,
    // not reached. Exactly on the band counts as outside.
    let late = |k: usize| if k == 2 * SEGMENT - 5 { 0.4 } else { 0.0 };
    let m = evaluate(
        ControllerKind::Pi,
        &scenario,
        &records(late, |_| [0.0; 2]),
        &settings,
    );
    let s = &m.steps[1];
    assert!(!s.reached);
    let expected = (2 * SEGMENT - 4) as f64 * T_S - 0.01;
    assert!((s.settling_time_s.expect("settles") - expected).abs() < 1e-15);

    // Just before the steady window: reached.
    let early = |k: usize| if k == 2 * SEGMENT - 9 { 0.4 } else { 0.0 };
    let m = evaluate(
        ControllerKind::Pi,
        &scenario,
        &records(early, |_| [0.0; 2]),
        &settings,
    );
    assert!(m.steps[1].reached);
}

#[test]
fn run_errors_saturation_and_violations() {
    let scenario = custom_scenario("two", 157.0, 0.01, &[0.0, 29.0]);
    let radius = U_DC_V / 3f64.sqrt();
    // Step 2: 4 cycles at 0.99 of the disk radius (saturated), one just below.
    let u_cmd = |k: usize| match k {
        k if (SEGMENT..SEGMENT + 4).contains(&k) => [0.0, 0.99 * radius],
        k if k == SEGMENT + 4 => [0.0, 0.98 * radius],
        // Outside the dq safety hexagon: beyond its vertex (2 rho / sqrt 3, 0).
        3 => [2.0 * radius / 3f64.sqrt() * 1.001, 0.0],
        // Just inside its vertex.
        4 => [2.0 * radius / 3f64.sqrt() * 0.999, 0.0],
        _ => [0.0, 0.0],
    };
    let error = |k: usize| if k == 7 { 3.0 } else { 1.0 };
    let mut recs = records(error, u_cmd);
    recs[5].actuation.status = actuation_status::OUTSIDE_DISK;
    recs[6].actuation.status = actuation_status::SOLVER_FAILED | actuation_status::OUTSIDE_DISK;
    recs[8].actuation.status = actuation_status::HEXAGON_LIMITED;
    let m = evaluate(
        ControllerKind::Nmpc,
        &scenario,
        &recs,
        &MetricsSettings::default(),
    );
    assert_eq!(m.cycles, 80);
    assert_eq!(m.hexagon_violations, 1);
    assert_eq!(m.disk_violations, 2);
    assert_eq!(m.qp_failures, 1);
    assert_eq!(m.inverter_hexagon_limited, 1);
    assert_eq!(m.max_current_error_a, 3.0);
    let rms = ((79.0 + 9.0) / 80.0f64).sqrt();
    assert!((m.rms_current_error_a - rms).abs() < 1e-12);
    assert_eq!(m.steps[1].voltage_saturated_fraction, 4.0 / 40.0);
    assert_eq!(m.steps[0].voltage_saturated_fraction, 2.0 / 40.0);
    // Compute: feedback 1000 + k ns plus prepare 500 ns, k = 0..80; within 1.6 %.
    assert!((m.compute_us.max - 1.579).abs() < 1e-9);
    assert!((m.compute_us.p50 - 1.539).abs() <= 1.539 / 64.0);
}

/// The JSON object has exactly the documented keys.
#[test]
fn json_shape() -> Result<(), Box<dyn std::error::Error>> {
    let scenario = custom_scenario("two", 157.0, 0.01, &[0.0, 29.0]);
    let recs = records(|_| 0.0, |_| [0.0; 2]);
    let m = evaluate(
        ControllerKind::Nmpc,
        &scenario,
        &recs,
        &MetricsSettings::default(),
    );
    let json = serde_json::to_value(&m)?;
    let keys = |v: &serde_json::Value| {
        let mut k: Vec<String> = v.as_object().expect("object").keys().cloned().collect();
        k.sort();
        k
    };
    assert_eq!(
        keys(&json),
        [
            "compute_us",
            "controller",
            "cycles",
            "disk_violations",
            "hexagon_violations",
            "max_current_error_a",
            "qp_failures",
            "rms_current_error_a",
            "scenario",
            "steps"
        ]
    );
    assert_eq!(keys(&json["compute_us"]), ["max", "p50", "p99"]);
    assert_eq!(
        keys(&json["steps"][0]),
        [
            "i_ref_a",
            "reached",
            "settling_time_s",
            "steady_error_a",
            "t_s",
            "torque_ref_nm",
            "voltage_saturated_fraction"
        ]
    );
    assert_eq!(json["controller"], "nmpc");
    assert_eq!(json["scenario"], "two");
    Ok(())
}
