//! The offset-free extended Kalman filter of eqs. 17-18 (authors-simulation §4.3).
//!
//! State `x = (psi_d, psi_q, v_d, v_q)` in (Wb, Wb, V, V): the flux and the additive voltage
//! disturbance of the augmented model (eq. 17), `dv/dt = 0`. Per sample k:
//!
//! 1. **Prediction** by one GL2 collocation step of `T_s` ([`crate::collocation`]) of eq. 3
//!    with the model stator resistance (0.4 Ohm) and the grey-box flux map, v held constant,
//!    from the previous corrected state, with the current electrical speed `omega_k` and the
//!    input `u_{k-1}`, the dq voltage commanded at the previous sample (the authors). The
//!    Jacobian `A = d x_p / d x = [d psi_next/d psi, d psi_next/d v; 0, I]` comes from the
//!    step's implicit-function-theorem sensitivities. `P_p = A P A' + W`.
//! 2. **Correction** with the flux pseudo-measurement `psi_meas = Psi_FEM(i_meas)` (eq. 18,
//!    computed by the caller on the FEM table), `C = [I 0]`:
//!    `K = P_p C' (C P_p C' + V)^-1`, `x_c = x_p + K (psi_meas - C x_p)`, and the covariance
//!    in the Joseph form `P_c = (I - K C) P_p (I - K C)' + K V K'`, then symmetrised. For the
//!    optimal gain this equals the authors' `(I - K C) P_p` in exact arithmetic; the Joseph
//!    form keeps `P_c` symmetric positive definite under rounding.
//!
//! Initial state `x0` = 0 and `P0` from the configuration (the authors: `P0 = W`).
//!
//! # Actuation delay (eq. 11)
//!
//! The voltage commanded at sample k is applied over the period `[t_{k+1}, t_{k+2})`, so the
//! period that ends at `t_k` was driven by `u_{k-2}`. The authors predict with `u_{k-1}`
//! anyway and let `v` absorb the difference (`delay_compensation = false`, the default).
//! With `delay_compensation = true` the filter predicts with the voltage actually applied,
//! `u_{k-2}`, and the estimate handed to the NMPC is predicted one period further, to
//! `t_{k+1}` (the instant the new voltage starts), with `u_{k-1}`, the voltage being applied
//! now; that extra prediction does not enter the filter's own state or covariance.
//!
//! Allocation-free, deterministic.

use nalgebra::{Matrix2, Matrix4, SMatrix, Vector2, Vector4};
use rsm_config::EkfConfig;
use rsm_machine::FluxModel;

use crate::collocation::{Gl2Integrator, StepInputs};

/// A 4x2 matrix (the Kalman gain).
type Matrix4x2 = SMatrix<f64, 4, 2>;

/// Invalid EKF parameters.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EkfSetupError {
    /// A covariance diagonal entry is outside [`EkfConfig::COVARIANCE_DIAG`].
    #[error("controller.ekf.{field}[{index}] = {value}: {reason}")]
    Covariance {
        /// The configuration key.
        field: &'static str,
        /// The entry.
        index: usize,
        /// Its value.
        value: f64,
        /// What is required (the configuration's reason, e.g. `must be > 0`).
        reason: String,
    },
}

/// Status bits of one EKF update, in [`EkfOutput::status`].
pub mod ekf_status {
    /// The prediction's collocation step failed; the prediction held the previous state
    /// (`A = I`) for this sample.
    pub const PREDICTION_FAILED: u64 = 1 << 0;
    /// The delay-compensating look-ahead step failed; the corrected estimate was used.
    pub const LOOKAHEAD_FAILED: u64 = 1 << 1;
    /// The innovation covariance was singular or the measurement not finite; the
    /// correction was skipped.
    pub const CORRECTION_SKIPPED: u64 = 1 << 2;
}

/// The estimate after one update.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EkfOutput {
    /// The flux for the NMPC's initial state (d, q) in Wb: the corrected estimate at the
    /// sampling instant, or, with delay compensation, its prediction to the next one.
    pub psi_for_control_dq_wb: Vector2<f64>,
    /// The corrected flux at the sampling instant (d, q) in Wb.
    pub psi_corrected_dq_wb: Vector2<f64>,
    /// The estimated disturbance v (d, q) in V.
    pub v_dq_v: Vector2<f64>,
    /// Newton steps of the prediction's collocation solve.
    pub newton_iterations: u32,
    /// Bits of [`ekf_status`].
    pub status: u64,
}

/// The EKF of eqs. 17-18 with its state, covariance and input history.
#[derive(Debug, Clone, PartialEq)]
pub struct Ekf {
    integrator: Gl2Integrator,
    process_noise: Matrix4<f64>,
    measurement_noise: Matrix2<f64>,
    initial_covariance: Matrix4<f64>,
    delay_compensation: bool,
    x: Vector4<f64>,
    p: Matrix4<f64>,
    /// Voltage commanded at the previous sample, u_{k-1}, (d, q) in V.
    u_prev_dq_v: Vector2<f64>,
    /// Voltage commanded two samples ago, u_{k-2}, (d, q) in V.
    u_prev2_dq_v: Vector2<f64>,
    /// Warm start of the prediction's stage current.
    i_warm_dq_a: Vector2<f64>,
    /// Warm start of the look-ahead's stage current.
    i_warm_ahead_dq_a: Vector2<f64>,
}

impl Ekf {
    /// A filter with `x0 = 0`, `P0` and the noise covariances of `config`, predicting with
    /// `integrator` (its step must be the sampling time, its resistance the model's).
    pub fn new(config: &EkfConfig, integrator: Gl2Integrator) -> Result<Self, EkfSetupError> {
        let check = |field: &'static str, values: &[f64]| {
            for (index, &value) in values.iter().enumerate() {
                EkfConfig::COVARIANCE_DIAG.check(value).map_err(|reason| {
                    EkfSetupError::Covariance {
                        field,
                        index,
                        value,
                        reason,
                    }
                })?;
            }
            Ok(())
        };
        check("process_noise_diag", &config.process_noise_diag)?;
        check("measurement_noise_diag", &config.measurement_noise_diag)?;
        check("initial_covariance_diag", &config.initial_covariance_diag)?;
        let initial_covariance =
            Matrix4::from_diagonal(&Vector4::from(config.initial_covariance_diag));
        Ok(Self {
            integrator,
            process_noise: Matrix4::from_diagonal(&Vector4::from(config.process_noise_diag)),
            measurement_noise: Matrix2::from_diagonal(&Vector2::from(
                config.measurement_noise_diag,
            )),
            initial_covariance,
            delay_compensation: config.delay_compensation,
            x: Vector4::zeros(),
            p: initial_covariance,
            u_prev_dq_v: Vector2::zeros(),
            u_prev2_dq_v: Vector2::zeros(),
            i_warm_dq_a: Vector2::zeros(),
            i_warm_ahead_dq_a: Vector2::zeros(),
        })
    }

    /// Back to `x0 = 0`, `P0`, zero voltage history.
    pub fn reset(&mut self) {
        self.x = Vector4::zeros();
        self.p = self.initial_covariance;
        self.u_prev_dq_v = Vector2::zeros();
        self.u_prev2_dq_v = Vector2::zeros();
        self.i_warm_dq_a = Vector2::zeros();
        self.i_warm_ahead_dq_a = Vector2::zeros();
    }

    /// The corrected state `(psi_d, psi_q, v_d, v_q)` after the last update.
    pub fn state(&self) -> Vector4<f64> {
        self.x
    }

    /// The corrected covariance after the last update.
    pub fn covariance(&self) -> Matrix4<f64> {
        self.p
    }

    /// Whether the estimate for control is predicted to the next sampling instant.
    pub fn delay_compensation(&self) -> bool {
        self.delay_compensation
    }

    /// One sample: predict over the period that ended now, correct with the flux
    /// pseudo-measurement `psi_meas_dq_wb = Psi_FEM(i_meas)` (eq. 18). `omega_el_rad_s` is
    /// the current electrical speed.
    pub fn update<F: FluxModel>(
        &mut self,
        model: &F,
        psi_meas_dq_wb: &Vector2<f64>,
        omega_el_rad_s: f64,
    ) -> EkfOutput {
        let mut status = 0;
        // 1. Prediction (eq. 17, one GL2 step).
        let u_dq_v = if self.delay_compensation {
            self.u_prev2_dq_v
        } else {
            self.u_prev_dq_v
        };
        let psi = Vector2::new(self.x[0], self.x[1]);
        let v = Vector2::new(self.x[2], self.x[3]);
        let inputs = StepInputs {
            psi_dq_wb: psi,
            u_dq_v,
            v_dq_v: v,
            omega_el_rad_s,
        };
        let mut a = Matrix4::identity();
        let mut x_p = self.x;
        let mut newton_iterations = 0;
        match self.integrator.step(model, &inputs, &self.i_warm_dq_a) {
            Ok(step) => {
                x_p[0] = step.psi_next_dq_wb.x;
                x_p[1] = step.psi_next_dq_wb.y;
                a.fixed_view_mut::<2, 2>(0, 0)
                    .copy_from(&step.d_psi_next_d_psi);
                a.fixed_view_mut::<2, 2>(0, 2)
                    .copy_from(&step.d_psi_next_d_v());
                self.i_warm_dq_a = step.i_stage_dq_a;
                newton_iterations = step.iterations;
            }
            Err(_) => status |= ekf_status::PREDICTION_FAILED,
        }
        let p_p = a * self.p * a.transpose() + self.process_noise;

        // 2. Correction with psi_meas (eq. 18), C = [I 0].
        let innovation = psi_meas_dq_wb - Vector2::new(x_p[0], x_p[1]);
        let s = p_p.fixed_view::<2, 2>(0, 0) + self.measurement_noise;
        match s.try_inverse() {
            Some(s_inv) if innovation.iter().all(|e| e.is_finite()) => {
                let k: Matrix4x2 = p_p.fixed_view::<4, 2>(0, 0) * s_inv;
                self.x = x_p + k * innovation;
                let mut i_kc: Matrix4<f64> = Matrix4::identity();
                i_kc.fixed_view_mut::<4, 2>(0, 0)
                    .zip_apply(&k, |ikc, kk| *ikc -= kk);
                let joseph: Matrix4<f64> =
                    i_kc * p_p * i_kc.transpose() + k * self.measurement_noise * k.transpose();
                self.p = (joseph + joseph.transpose()) * 0.5;
            }
            _ => {
                status |= ekf_status::CORRECTION_SKIPPED;
                self.x = x_p;
                self.p = p_p;
            }
        }

        let psi_corrected = Vector2::new(self.x[0], self.x[1]);
        let v_est = Vector2::new(self.x[2], self.x[3]);
        // 3. Optional look-ahead to the instant the new voltage starts.
        let psi_for_control = if self.delay_compensation {
            let ahead = StepInputs {
                psi_dq_wb: psi_corrected,
                u_dq_v: self.u_prev_dq_v,
                v_dq_v: v_est,
                omega_el_rad_s,
            };
            match self.integrator.step(model, &ahead, &self.i_warm_ahead_dq_a) {
                Ok(step) => {
                    self.i_warm_ahead_dq_a = step.i_stage_dq_a;
                    step.psi_next_dq_wb
                }
                Err(_) => {
                    status |= ekf_status::LOOKAHEAD_FAILED;
                    psi_corrected
                }
            }
        } else {
            psi_corrected
        };
        EkfOutput {
            psi_for_control_dq_wb: psi_for_control,
            psi_corrected_dq_wb: psi_corrected,
            v_dq_v: v_est,
            newton_iterations,
            status,
        }
    }

    /// Records the dq voltage commanded at this sample (applied over the next period,
    /// eq. 11); it is `u_{k-1}` of the next [`Ekf::update`]. A non-finite voltage is
    /// recorded as zero.
    pub fn record_commanded_voltage(&mut self, u_dq_v: &Vector2<f64>) {
        self.u_prev2_dq_v = self.u_prev_dq_v;
        self.u_prev_dq_v = if u_dq_v.iter().all(|u| u.is_finite()) {
            *u_dq_v
        } else {
            Vector2::zeros()
        };
    }
}
