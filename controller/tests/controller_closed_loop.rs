//! Both controllers in closed loop with the plant emulator (FEM plant, R_s = 0.45 Ohm, the
//! average inverter, the one-period actuation delay) on the paper's hardest step,
//! 14.5 -> 58 N m at 157 rad/s.

use rsm_config::{Config, ControllerKind, StartMode};
use rsm_controller::{CurrentController, build_controller};
use rsm_ipc::{Actuation, Setpoint};
use rsm_machine::fem::MachineData;
use rsm_plant::Plant;

const SPEED_RAD_S: f64 = 157.0;
/// Samples at 14.5 N m before the step (0.1 s), and of the step (0.25 s).
const BEFORE: usize = 400;
const STEP: usize = 1000;

fn config_dir() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config")
}

/// Per sample of the 58 N m segment: |i - i_ref| in A (measured current), |i_ref| in A,
/// and whether the command was on the disk (within 1 %: the NMPC meets it through its
/// linearisation, so up to the SCQP's first-order error).
struct StepRecord {
    error_a: Vec<f64>,
    reference_a: f64,
    saturated: Vec<bool>,
    /// |u_ref| of the last sample: the steady-state voltage of eq. 3 at the reference.
    steady_state_v: f64,
    /// The disk radius u_dc / sqrt(3) in V.
    radius_v: f64,
}

fn run(kind: ControllerKind, delay_compensation: bool) -> StepRecord {
    let mut config = Config::load(config_dir().join("default.toml")).expect("default config");
    config.controller.kind = kind;
    config.controller.ekf.delay_compensation = delay_compensation;
    config.plant.start.mode = StartMode::AtSpeed;
    let machine = MachineData::load(config_dir().join("rsm_fem.json")).expect("machine data");
    let mut plant = Plant::new(&config, &machine, SPEED_RAD_S).expect("plant");
    let mut controller = build_controller(&config, &machine).expect("controller");
    let mut m = plant.sample();
    let mut applied = Actuation {
        duty_abc: [0.5; 3],
        ..Actuation::default()
    };
    let radius = 556.0 / 3f64.sqrt();
    let mut record = StepRecord {
        error_a: Vec::new(),
        reference_a: 0.0,
        saturated: Vec::new(),
        steady_state_v: 0.0,
        radius_v: radius,
    };
    for k in 0..BEFORE + STEP {
        let setpoint = Setpoint {
            seq: m.seq,
            torque_ref_nm: if k < BEFORE { 14.5 } else { 58.0 },
            speed_ref_rad_s: SPEED_RAD_S,
        };
        let (actuation, state) = controller.feedback(&m, &setpoint);
        controller.prepare();
        assert!(
            rsm_inverter::is_in_safety_hexagon_dq(&state.u_cmd_dq_v.into(), state.u_dc_v),
            "{kind:?} sample {k}: command outside the safety hexagon"
        );
        let (next, _) = plant.step(&applied, SPEED_RAD_S);
        if k >= BEFORE {
            // The measured current of this sample (ideal sensors by default).
            let i_ref = nalgebra::Vector2::from(state.i_ref_dq_a);
            let i = nalgebra::Vector2::from(state.i_meas_dq_a);
            record.error_a.push((i - i_ref).norm());
            record.reference_a = i_ref.norm();
            let u = nalgebra::Vector2::from(state.u_cmd_dq_v);
            record.saturated.push(u.norm() >= 0.99 * radius);
            record.steady_state_v = nalgebra::Vector2::from(state.u_ref_dq_v).norm();
        }
        applied = actuation;
        m = next;
    }
    record
}

/// NMPC: saturated right after the step, then reaches the reference (error below 2 % of
/// |i_ref|) well within the step and ends offset-free (below 0.5 %), despite the model
/// mismatch (grey-box, 0.4 Ohm vs FEM, 0.45 Ohm); with and without delay compensation.
#[test]
fn nmpc_reaches_the_reference_in_the_saturated_step() {
    for compensation in [false, true] {
        let r = run(ControllerKind::Nmpc, compensation);
        assert!(
            r.saturated[1..5].iter().all(|s| *s),
            "compensation {compensation}: not saturated after the step"
        );
        let reached = r
            .error_a
            .iter()
            .position(|e| *e < 0.02 * r.reference_a)
            .expect("reaches the reference");
        assert!(
            reached < STEP / 2,
            "compensation {compensation}: reached after {reached} samples"
        );
        let last = r.error_a[STEP - 1];
        assert!(
            last < 0.005 * r.reference_a,
            "compensation {compensation}: steady error {last} A of {} A",
            r.reference_a
        );
        assert!(
            r.error_a[STEP - 200..]
                .iter()
                .all(|e| *e < 0.02 * r.reference_a)
        );
        let rms = (r.error_a.iter().map(|e| e * e).sum::<f64>() / STEP as f64).sqrt();
        let saturated = r.saturated.iter().filter(|s| **s).count();
        eprintln!(
            "NMPC, delay compensation {compensation}: reached 2 % after {reached} samples, \
             steady error {last:.4} A of {:.2} A, RMS error over the step {rms:.4} A, \
             {saturated} samples on the disk",
            r.reference_a
        );
    }
}

/// PI baseline: stays voltage-saturated through the whole step, from its first sample, and
/// does not reach the reference (the paper's finding).
///
/// Where saturation must hold: the steady-state voltage of the 58 N m reference at
/// 157 rad/s (`|R i_ref + w J psi(i_ref)|`) is within 10 % of the disk radius (asserted), so a
/// command inside the disk leaves a margin of at most some 32 V for the PI part; its
/// proportional gain (`500 1/s` times the reduced inductance, several V/A) turns the error
/// of every sample of the step (at least 5.5 A, asserted; 7.9 A at the end) into more
/// than that margin, so every sample of the step is on the disk.
#[test]
fn pi_stays_saturated_and_misses_the_reference() {
    let r = run(ControllerKind::Pi, false);
    assert!(
        r.steady_state_v > 0.9 * r.radius_v,
        "the reference's steady state {} V is far inside the disk {} V",
        r.steady_state_v,
        r.radius_v
    );
    let smallest_error = r.error_a.iter().copied().fold(f64::INFINITY, f64::min);
    let left = r.saturated.iter().filter(|s| !**s).count();
    let first_left = r.saturated.iter().position(|s| !*s);
    eprintln!(
        "PI: steady state of the reference {:.1} V, disk {:.1} V; smallest error \
         {smallest_error:.2} A; {left} of {STEP} samples of the step off the disk (first: \
         {first_left:?})",
        r.steady_state_v, r.radius_v
    );
    assert!(
        r.saturated.iter().all(|s| *s),
        "PI left saturation in {left} of {STEP} samples of the step, first at sample {first_left:?}"
    );
    assert!(smallest_error > 5.5, "error down to {smallest_error} A");
    let last = r.error_a[STEP - 1];
    assert!(
        last > 0.02 * r.reference_a,
        "PI reached the reference: error {last} A"
    );
    let rms = (r.error_a.iter().map(|e| e * e).sum::<f64>() / STEP as f64).sqrt();
    eprintln!(
        "PI: final error {last:.4} A of {:.2} A, RMS error over the step {rms:.4} A",
        r.reference_a
    );
}
