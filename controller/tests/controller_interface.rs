//! The controller interface for both controllers: measurement frame, one-period angle
//! advance, SVM output, telemetry, determinism.

use nalgebra::{Vector2, Vector3};
use rsm_config::{Config, ControllerKind};
use rsm_controller::{Controller, CurrentController, build_controller};
use rsm_ipc::{Actuation, ControllerState, Measurement, Setpoint};
use rsm_machine::fem::MachineData;

const T_S: f64 = 250e-6;

fn config_dir() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config")
}

fn machine() -> MachineData {
    MachineData::load(config_dir().join("rsm_fem.json")).expect("machine data loads")
}

fn controller(kind: ControllerKind) -> Controller {
    let mut config = Config::default();
    config.controller.kind = kind;
    config.controller.model.flux_fit_file = config_dir().join("greybox_fit.toml");
    build_controller(&config, &machine()).expect("controller builds")
}

fn kinds() -> Vec<ControllerKind> {
    vec![ControllerKind::Nmpc, ControllerKind::Pi]
}

/// A synthetic measurement sequence: rotating balanced currents with a slowly varying
/// amplitude, the rotor turning at 157 rad/s.
fn measurement(k: u64) -> Measurement {
    let t = k as f64 * T_S;
    let omega_m = 157.0;
    let theta_m = (omega_m * t).rem_euclid(2.0 * std::f64::consts::PI);
    let phi = 2.0 * theta_m;
    let amplitude = 20.0 + 5.0 * (40.0 * t).sin();
    let third = 2.0 * std::f64::consts::PI / 3.0;
    let i_abc = [0.0, 1.0, 2.0].map(|n| amplitude * (phi + 1.1 - n * third).cos());
    Measurement {
        seq: k,
        t_sample_ns: k * 250_000,
        i_abc_a: i_abc,
        theta_m_rad: theta_m,
        omega_m_rad_s: omega_m,
        u_dc_v: 556.0,
    }
}

fn setpoint(k: u64) -> Setpoint {
    Setpoint {
        seq: k,
        torque_ref_nm: if k < 100 { 29.0 } else { 58.0 },
        speed_ref_rad_s: 157.0,
    }
}

/// The actuation without its timing fields (the only non-deterministic ones).
fn without_timing(a: &Actuation) -> Actuation {
    Actuation {
        ekf_ns: 0,
        feedback_ns: 0,
        preparation_ns: 0,
        ..*a
    }
}

/// The alpha-beta reference is the commanded dq voltage rotated by phi_el + T_s omega_el,
/// the duty cycles are the SVM's, the telemetry's measured current is the Park transform of
/// the phase currents at phi_el = n_p theta_m.
#[test]
fn output_uses_the_one_period_angle_advance() {
    for kind in kinds() {
        let mut c = controller(kind);
        for k in 0..200 {
            let m = measurement(k);
            let (a, s): (Actuation, ControllerState) = c.step(&m, &setpoint(k));
            assert_eq!(a.seq, k);
            assert_eq!(s.seq, k);
            let phi = 2.0 * m.theta_m_rad;
            let omega_el = 2.0 * m.omega_m_rad_s;
            assert_eq!(s.omega_el_rad_s, omega_el);
            let i_ab = rsm_inverter::alpha_beta_from_abc(&Vector3::from(m.i_abc_a));
            let i_dq = rsm_inverter::dq_from_alpha_beta(&i_ab, phi);
            assert_eq!(s.i_meas_dq_a, [i_dq.x, i_dq.y]);
            let u_ab = rsm_inverter::alpha_beta_from_dq(
                &Vector2::from(s.u_cmd_dq_v),
                phi + T_S * omega_el,
            );
            assert_eq!(a.u_alpha_beta_v, [u_ab.x, u_ab.y], "{kind:?} sample {k}");
            let svm = rsm_inverter::svm_from_alpha_beta(&u_ab, m.u_dc_v);
            assert_eq!(a.duty_abc, [svm.duty_abc.x, svm.duty_abc.y, svm.duty_abc.z]);
            assert_eq!(s.u_dc_v, 556.0);
        }
    }
}

/// Same inputs, same bits (all but the stage durations); `reset` restarts the sequence.
#[test]
fn controllers_are_deterministic() {
    for kind in kinds() {
        let mut a = controller(kind);
        let mut b = controller(kind);
        let mut first_run = Vec::new();
        for k in 0..300 {
            let (act_a, st_a) = a.step(&measurement(k), &setpoint(k));
            let (act_b, st_b) = b.step(&measurement(k), &setpoint(k));
            assert_eq!(
                without_timing(&act_a),
                without_timing(&act_b),
                "{kind:?} sample {k}"
            );
            assert_eq!(st_a, st_b, "{kind:?} sample {k}");
            first_run.push((without_timing(&act_a), st_a));
        }
        a.reset();
        for (k, expected) in first_run.iter().enumerate() {
            let (act, st) = a.step(&measurement(k as u64), &setpoint(k as u64));
            assert_eq!(
                (without_timing(&act), st),
                *expected,
                "{kind:?} after reset, sample {k}"
            );
        }
    }
}

/// The output stage's flags: a command projected onto the disk is not "outside" (rounding
/// tolerance); one beyond the disk and the inverter hexagon is flagged twice and realised
/// on the hexagon's boundary, keeping its angle.
#[test]
fn output_stage_flags_disk_and_hexagon() {
    use rsm_controller::actuation::output_stage;
    use rsm_ipc::actuation_status::{HEXAGON_LIMITED, OUTSIDE_DISK};
    let u_dc = 556.0;
    for angle in [0.0, 0.3, 1.0, 2.2, 4.0] {
        let (on_disk, projected) =
            rsm_inverter::project_onto_disk(&Vector2::new(400.0, -250.0), u_dc);
        assert!(projected);
        let stage = output_stage(&on_disk, angle, 314.0, T_S, u_dc);
        assert_eq!(stage.status, 0, "angle {angle}");
        assert!((stage.u_realised_dq_v - on_disk).amax() < 1e-9);
    }
    // 350 V at 30 degrees from the alpha axis: outside the disk (321 V) and the hexagon's
    // flat side (321 V there).
    let u = Vector2::new(350.0, 0.0);
    let angle = std::f64::consts::PI / 6.0 - T_S * 314.0;
    let stage = output_stage(&u, angle, 314.0, T_S, u_dc);
    assert_eq!(stage.status, HEXAGON_LIMITED | OUTSIDE_DISK);
    let realised = stage.u_realised_dq_v;
    assert!((realised.norm() - u_dc / 3f64.sqrt()).abs() < 1e-9);
    assert!(realised.y.abs() < 1e-9 && realised.x > 0.0);
}
