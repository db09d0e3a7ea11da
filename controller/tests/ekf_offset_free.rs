//! The offset-free EKF (eqs. 17-18): convergence to a voltage offset injected into a
//! simulated plant (the GL2 model itself, with the one-period actuation delay of eq. 11),
//! absorption of the stator-resistance mismatch, and the covariance invariants.

mod estimation_support;

use estimation_support::{CoEnergyFlux, j};
use nalgebra::{Matrix4, Vector2};
use rsm_config::EkfConfig;
use rsm_controller::collocation::{Gl2Integrator, NewtonSettings, StepInputs};
use rsm_controller::ekf::{Ekf, EkfOutput, EkfSetupError};
use rsm_machine::FluxModel;

const T_S: f64 = 250e-6;
const R_MODEL: f64 = 0.4;
const OMEGA: f64 = 314.0;

fn gl2(r_s: f64) -> Gl2Integrator {
    Gl2Integrator::new(T_S, r_s, NewtonSettings::default()).expect("valid integrator")
}

fn ekf(delay_compensation: bool) -> Ekf {
    let config = EkfConfig {
        delay_compensation,
        ..EkfConfig::default()
    };
    Ekf::new(&config, gl2(R_MODEL)).expect("valid EKF")
}

/// A plant that is the GL2 model with resistance `r_s` and a constant disturbance, driven
/// with the one-period delay of eq. 11: the voltage commanded at sample k acts over
/// [t_{k+1}, t_{k+2}).
struct Plant {
    integrator: Gl2Integrator,
    v_dq_v: Vector2<f64>,
    psi_dq_wb: Vector2<f64>,
    i_warm: Vector2<f64>,
    /// Commanded at the previous sample: applied over the period from this sample on.
    u_applied: Vector2<f64>,
}

impl Plant {
    fn new(r_s: f64, v_dq_v: Vector2<f64>, psi_dq_wb: Vector2<f64>) -> Self {
        Self {
            integrator: gl2(r_s),
            v_dq_v,
            psi_dq_wb,
            i_warm: Vector2::zeros(),
            u_applied: Vector2::zeros(),
        }
    }

    /// Simulates one period; `u_commanded` (from the sample at its start) acts one period later.
    fn period(&mut self, u_commanded: Vector2<f64>) {
        let step = self
            .integrator
            .step(
                &CoEnergyFlux,
                &StepInputs {
                    psi_dq_wb: self.psi_dq_wb,
                    u_dq_v: self.u_applied,
                    v_dq_v: self.v_dq_v,
                    omega_el_rad_s: OMEGA,
                },
                &self.i_warm,
            )
            .expect("plant step converges");
        self.psi_dq_wb = step.psi_next_dq_wb;
        self.i_warm = step.i_stage_dq_a;
        self.u_applied = u_commanded;
    }
}

/// The covariance is exactly symmetric and positive definite.
fn assert_spd(p: &Matrix4<f64>, k: usize) {
    assert_eq!(*p, p.transpose(), "sample {k}: P not symmetric");
    let eig = p.symmetric_eigenvalues();
    assert!(
        eig.min() > 0.0,
        "sample {k}: P not positive definite, eigenvalues {eig:?}"
    );
}

/// Runs plant and filter in closed sampling order for `n` samples with the commanded
/// voltage `u(k)`; returns the last output and the plant flux at that sample.
fn run(
    filter: &mut Ekf,
    plant: &mut Plant,
    n: usize,
    u: impl Fn(usize) -> Vector2<f64>,
    mut check: impl FnMut(usize, &EkfOutput, &Ekf, &Plant),
) -> (EkfOutput, Vector2<f64>) {
    let mut out = None;
    for k in 0..n {
        // Sample k: measure, estimate, command.
        let o = filter.update(&CoEnergyFlux, &plant.psi_dq_wb, OMEGA);
        check(k, &o, filter, plant);
        out = Some((o, plant.psi_dq_wb));
        let u_k = u(k);
        filter.record_commanded_voltage(&u_k);
        plant.period(u_k);
    }
    out.expect("n > 0")
}

fn sinusoidal_voltage(k: usize) -> Vector2<f64> {
    let t = k as f64 * T_S;
    Vector2::new(
        -150.0 + 80.0 * (2.0 * std::f64::consts::PI * 70.0 * t).sin(),
        200.0 + 60.0 * (2.0 * std::f64::consts::PI * 45.0 * t).cos(),
    )
}

/// Authors' mode (no delay compensation): with the delayed plant and a time-varying input
/// the disturbance estimate also absorbs the delay, but once the voltage is constant the
/// estimate converges to the injected offset, and the flux estimate to the plant's flux.
#[test]
fn converges_to_injected_offset_once_the_input_is_constant() {
    let v_true = Vector2::new(15.0, -8.0);
    let mut filter = ekf(false);
    let mut plant = Plant::new(
        R_MODEL,
        v_true,
        CoEnergyFlux.psi_dq_wb(&Vector2::new(5.0, 10.0)),
    );
    let u_const = sinusoidal_voltage(400);
    let (out, psi_plant) = run(
        &mut filter,
        &mut plant,
        800,
        |k| {
            if k < 400 {
                sinusoidal_voltage(k)
            } else {
                u_const
            }
        },
        |k, _, f, _| assert_spd(&f.covariance(), k),
    );
    let err_v = (out.v_dq_v - v_true).amax();
    assert!(
        err_v < 1e-9,
        "v estimate {:?} vs injected {v_true:?}",
        out.v_dq_v
    );
    let err_psi = (out.psi_corrected_dq_wb - psi_plant).amax();
    assert!(err_psi < 1e-9, "psi error {err_psi:e} Wb");
    assert_eq!(out.psi_for_control_dq_wb, out.psi_corrected_dq_wb);
    assert_eq!(out.status, 0);
}

/// With delay compensation the filter predicts with the voltage actually applied, so it
/// converges to the offset under a time-varying input too; the estimate for control is the
/// plant flux one period ahead. Without compensation the same run leaves a clearly larger
/// disturbance error (the delay is absorbed into v).
#[test]
fn delay_compensation_converges_under_time_varying_input() {
    let v_true = Vector2::new(-20.0, 12.0);
    let psi0 = CoEnergyFlux.psi_dq_wb(&Vector2::new(-3.0, 8.0));
    let mut errors = [0.0; 2];
    for (slot, compensation) in [(0, false), (1, true)] {
        let mut filter = ekf(compensation);
        let mut plant = Plant::new(R_MODEL, v_true, psi0);
        let mut worst_late_error: f64 = 0.0;
        let mut previous_lookahead: Option<Vector2<f64>> = None;
        run(
            &mut filter,
            &mut plant,
            1200,
            sinusoidal_voltage,
            |k, o, f, p| {
                assert_spd(&f.covariance(), k);
                if k >= 600 {
                    worst_late_error = worst_late_error.max((o.v_dq_v - v_true).amax());
                    if compensation {
                        // The previous sample's look-ahead predicted this sample's flux.
                        if let Some(ahead) = previous_lookahead {
                            let err = (ahead - p.psi_dq_wb).amax();
                            assert!(err < 1e-9, "sample {k}: look-ahead error {err:e} Wb");
                        }
                    }
                }
                previous_lookahead = Some(o.psi_for_control_dq_wb);
            },
        );
        errors[slot] = worst_late_error;
    }
    assert!(
        errors[1] < 1e-9,
        "compensated: worst v error {:e} V",
        errors[1]
    );
    assert!(
        errors[0] > 1e3 * errors[1],
        "uncompensated v error {:e} V should be far larger than compensated {:e} V",
        errors[0],
        errors[1]
    );
}

/// Plant R_s = 0.45 Ohm, model 0.4 Ohm, no injected offset, plant at a steady state: the
/// disturbance estimate converges to -(0.45 - 0.4) i_ss (eq. 17 absorbs the mismatch) and
/// the flux estimate to the plant's.
#[test]
fn disturbance_absorbs_resistance_mismatch() {
    let r_plant = 0.45;
    let i_ss = Vector2::new(16.45, 31.99);
    let psi_ss = CoEnergyFlux.psi_dq_wb(&i_ss);
    // Steady state of eq. 3: 0 = u - R i - omega J psi.
    let u_ss = i_ss * r_plant + j() * psi_ss * OMEGA;
    let mut filter = ekf(false);
    let mut plant = Plant::new(r_plant, Vector2::zeros(), psi_ss);
    // The plant starts in steady state with u_ss already applied.
    plant.u_applied = u_ss;
    filter.record_commanded_voltage(&u_ss);
    filter.record_commanded_voltage(&u_ss);
    let (out, _) = run(
        &mut filter,
        &mut plant,
        600,
        |_| u_ss,
        |k, _, f, _| assert_spd(&f.covariance(), k),
    );
    let err_plant = (plant.psi_dq_wb - psi_ss).amax();
    assert!(
        err_plant < 1e-12,
        "plant left its steady state by {err_plant:e} Wb"
    );
    let expected_v = -(r_plant - R_MODEL) * i_ss;
    let err_v = (out.v_dq_v - expected_v).amax();
    assert!(
        err_v < 1e-7,
        "v estimate {:?} vs {expected_v:?}",
        out.v_dq_v
    );
    let err_psi = (out.psi_corrected_dq_wb - psi_ss).amax();
    assert!(err_psi < 1e-9, "psi error {err_psi:e} Wb");
}

/// Same inputs, same bits; `reset` returns to the initial state.
#[test]
fn update_is_deterministic_and_reset_restores_the_initial_state() {
    let mut a = ekf(true);
    let mut b = ekf(true);
    let fresh = a.clone();
    for k in 0..50 {
        let psi = CoEnergyFlux.psi_dq_wb(&Vector2::new(0.3 * k as f64, -0.2 * k as f64));
        let oa = a.update(&CoEnergyFlux, &psi, OMEGA);
        let ob = b.update(&CoEnergyFlux, &psi, OMEGA);
        assert_eq!(oa, ob);
        a.record_commanded_voltage(&sinusoidal_voltage(k));
        b.record_commanded_voltage(&sinusoidal_voltage(k));
    }
    assert_eq!(a, b);
    a.reset();
    assert_eq!(a, fresh);
}

#[test]
fn invalid_covariance_is_rejected() {
    let config = EkfConfig {
        measurement_noise_diag: [2.0, 0.0],
        ..EkfConfig::default()
    };
    assert_eq!(
        Ekf::new(&config, gl2(R_MODEL)),
        Err(EkfSetupError::Covariance {
            field: "measurement_noise_diag",
            index: 1,
            value: 0.0,
            reason: "must be > 0".to_owned(),
        })
    );
}
