//! The measurement side and the output stage shared by both controllers.
//!
//! - Measurement: `i_dq = dq_from_alpha_beta(alpha_beta_from_abc(i_abc), phi_el)` with the
//!   electrical angle `phi_el = n_p theta_m` ([`crate::references::electrical_angle_rad`]).
//! - Output: the dq voltage of the sampling instant goes to alpha-beta with the one-period
//!   angle advance `phi_el + T_s omega_el` (authors-simulation §2.5 and §4.5: the voltage is
//!   applied over the next PWM period, eq. 11), then to the SVM duty cycles
//!   ([`rsm_inverter::svm_from_alpha_beta`]).

use nalgebra::{Vector2, Vector3};
use rsm_ipc::{Actuation, actuation_status};

/// Relative tolerance of the `OUTSIDE_DISK` flag: a command projected onto the disk may
/// exceed the radius by a few ulps.
const DISK_TOLERANCE: f64 = 1e-9;

/// The measured phase currents in the rotor frame at electrical angle `phi_el_rad`, in A.
pub fn current_dq_from_abc(i_abc_a: &[f64; 3], phi_el_rad: f64) -> Vector2<f64> {
    let i_alpha_beta = rsm_inverter::alpha_beta_from_abc(&Vector3::from(*i_abc_a));
    rsm_inverter::dq_from_alpha_beta(&i_alpha_beta, phi_el_rad)
}

/// The output stage of one sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OutputStage {
    /// The alpha-beta voltage reference sent to the modulator, in V.
    pub u_alpha_beta_v: Vector2<f64>,
    /// The SVM duty cycles of legs a, b, c.
    pub duty_abc: [f64; 3],
    /// The dq voltage (frame of the sampling instant) the modulator realises: equal to the
    /// command unless the SVM limited it to the inverter hexagon, in V.
    pub u_realised_dq_v: Vector2<f64>,
    /// [`actuation_status`] bits: `HEXAGON_LIMITED` (the SVM limited the reference to the
    /// inverter hexagon), `OUTSIDE_DISK` (the command exceeds `u_dc/sqrt(3)` by more than
    /// a relative 1e-9, or is not finite).
    pub status: u64,
}

/// dq command (frame of the sampling instant) -> alpha-beta with the one-period angle advance
/// `phi_el + T_s omega_el` -> SVM at the measured `u_dc_v`.
pub fn output_stage(
    u_dq_v: &Vector2<f64>,
    phi_el_rad: f64,
    omega_el_rad_s: f64,
    sampling_time_s: f64,
    u_dc_v: f64,
) -> OutputStage {
    let angle = phi_el_rad + sampling_time_s * omega_el_rad_s;
    let u_alpha_beta = rsm_inverter::alpha_beta_from_dq(u_dq_v, angle);
    let svm = rsm_inverter::svm_from_alpha_beta(&u_alpha_beta, u_dc_v);
    let mut status = 0;
    if svm.limited {
        status |= actuation_status::HEXAGON_LIMITED;
    }
    // Written so that a NaN command counts as outside.
    let inside_disk = u_dq_v.norm() <= rsm_inverter::disk_radius_v(u_dc_v) * (1.0 + DISK_TOLERANCE);
    if !inside_disk {
        status |= actuation_status::OUTSIDE_DISK;
    }
    OutputStage {
        u_alpha_beta_v: u_alpha_beta,
        duty_abc: svm.duty_abc.into(),
        u_realised_dq_v: rsm_inverter::dq_from_alpha_beta(&svm.u_alpha_beta_v, angle),
        status,
    }
}

impl OutputStage {
    /// The actuation answering measurement `seq` with the stage durations and extra status
    /// bits; the controller's receive/send timestamps are left at 0 for the transport.
    pub fn actuation(
        &self,
        seq: u64,
        timing: &StageTiming,
        qp_iterations: u64,
        status: u64,
    ) -> Actuation {
        Actuation {
            seq,
            u_alpha_beta_v: self.u_alpha_beta_v.into(),
            duty_abc: self.duty_abc,
            t_ctrl_rx_ns: 0,
            t_ctrl_tx_ns: 0,
            ekf_ns: timing.ekf_ns,
            feedback_ns: timing.feedback_ns,
            preparation_ns: timing.preparation_ns,
            qp_iterations,
            status: self.status | status,
        }
    }
}

/// Stage durations of one cycle in ns (monotonic clock; timing fields only, never used in
/// the numbers).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StageTiming {
    /// The estimator (EKF).
    pub ekf_ns: u64,
    /// The feedback after the estimator: references, QP (or PI law), output stage.
    pub feedback_ns: u64,
    /// The previous cycle's preparation.
    pub preparation_ns: u64,
}

/// Nanoseconds elapsed since `start`, saturating.
pub fn elapsed_ns(start: std::time::Instant) -> u64 {
    u64::try_from(start.elapsed().as_nanos()).unwrap_or(u64::MAX)
}
