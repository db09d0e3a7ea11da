//! The CS-NMPC current controller (paper Fig. 4): encoder signals, the EKF of eqs. 17-18,
//! the MTPA references and the RTI solver of eq. 14 ([`crate::nmpc::RtiSolver`]).
//!
//! Per sample k ([`CurrentController::feedback`]):
//!
//! 1. `phi_el = n_p theta_m`, `omega_el` from the encoder speed
//!    ([`crate::references::SpeedFilter`]), `i_meas` in the rotor frame at `phi_el`.
//! 2. EKF ([`crate::ekf`]): predict with the voltage commanded at the previous sample (or,
//!    with delay compensation, the one applied over the last period) and correct with
//!    `psi_meas = Psi_FEM(i_meas)` (bilinear FEM table, eq. 18). Timed as `ekf_ns`.
//! 3. References: `i_ref` = MTPA(m*), `psi_ref = Psi_FEM(i_ref)`,
//!    `u_ref = R_s i_ref + omega_el J psi_ref - v_est` ([`crate::references`]).
//! 4. RTI feedback with `psi_est`, `(omega_el, v_est, u_dc)` and the references: one QP,
//!    `u_0` in the dq frame of the sampling instant.
//! 5. Output stage ([`crate::actuation::output_stage`]): alpha-beta at the advanced angle
//!    `phi_el + T_s omega_el` (authors-simulation §4.5), SVM duties. The dq voltage the SVM
//!    realises is recorded as the EKF's input of the next sample (equal to `u_0` unless the
//!    SVM had to limit it to the inverter hexagon).
//!
//! Steps 3-5 are timed as `feedback_ns`. [`CurrentController::prepare`] runs the RTI
//! preparation (shift, linearise, condense, factorise); its duration is reported with the
//! next actuation.
//!
//! The telemetry's `qp_status` packs the outcome: bits 0-7 the [`RtiStatus`] code
//! ([`rti_status_code`]), bits 8-15 the EKF's [`crate::ekf::ekf_status`] bits, bit 16 set
//! when the preceding preparation had to restart from a reset trajectory
//! ([`QP_STATUS_PREPARATION_RESET`]).

use std::time::Instant;

use rsm_ipc::{Actuation, ControllerState, Measurement, Setpoint, actuation_status};
use rsm_machine::FluxModel;
use rsm_machine::fem::FemFluxMap;
use rsm_machine::greybox::GreyBoxFlux;

use crate::CurrentController;
use crate::actuation::{StageTiming, current_dq_from_abc, elapsed_ns, output_stage};
use crate::ekf::Ekf;
use crate::nmpc::{NmpcParams, NmpcReferences, PrepareStatus, RtiSolver, RtiStatus};
use crate::references::{ReferenceGenerator, SpeedFilter, electrical_angle_rad};

/// Bit of `ControllerState::qp_status`: the preparation before this feedback restarted the
/// iterate from a reset trajectory (its first linearisation failed).
pub const QP_STATUS_PREPARATION_RESET: u64 = 1 << 16;

/// The code of an [`RtiStatus`] in bits 0-7 of `ControllerState::qp_status`: 0 solved,
/// 1 QP iteration limit, 2 QP infeasible, 3 invalid input, 4 not prepared.
pub fn rti_status_code(status: RtiStatus) -> u64 {
    match status {
        RtiStatus::Solved => 0,
        RtiStatus::QpIterationLimit => 1,
        RtiStatus::QpInfeasible => 2,
        RtiStatus::InvalidInput => 3,
        RtiStatus::NotPrepared => 4,
    }
}

/// The NMPC controller: EKF + references + RTI.
#[derive(Debug, Clone)]
pub struct NmpcController {
    flux: GreyBoxFlux,
    fem: FemFluxMap,
    ekf: Ekf,
    rti: RtiSolver,
    /// The solver as built, for [`CurrentController::reset`].
    initial_rti: RtiSolver,
    references: ReferenceGenerator,
    speed: SpeedFilter,
    pole_pairs: f64,
    sampling_time_s: f64,
    preparation_ns: u64,
    preparation_reset: bool,
}

impl NmpcController {
    /// From its parts: the grey-box model of the EKF (the RTI solver holds its own copy),
    /// the bilinear FEM map of the pseudo-measurement, the EKF (predicting over
    /// `sampling_time_s`), the prepared RTI solver, the references and the speed filter.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        flux: GreyBoxFlux,
        fem: FemFluxMap,
        ekf: Ekf,
        rti: RtiSolver,
        references: ReferenceGenerator,
        speed: SpeedFilter,
        pole_pairs: f64,
        sampling_time_s: f64,
    ) -> Self {
        Self {
            flux,
            fem,
            ekf,
            initial_rti: rti.clone(),
            rti,
            references,
            speed,
            pole_pairs,
            sampling_time_s,
            preparation_ns: 0,
            preparation_reset: false,
        }
    }

    /// The EKF (state and covariance).
    pub fn ekf(&self) -> &Ekf {
        &self.ekf
    }

    /// The RTI solver (iterate, QP).
    pub fn rti(&self) -> &RtiSolver {
        &self.rti
    }
}

impl CurrentController for NmpcController {
    fn feedback(&mut self, m: &Measurement, s: &Setpoint) -> (Actuation, ControllerState) {
        let start = Instant::now();
        let phi_el = electrical_angle_rad(self.pole_pairs, m.theta_m_rad);
        let omega_el = self.speed.update(m.omega_m_rad_s);
        let i_meas = current_dq_from_abc(&m.i_abc_a, phi_el);
        let psi_meas = self.fem.psi_dq_wb(&i_meas);
        let estimate = self.ekf.update(&self.flux, &psi_meas, omega_el);
        let ekf_ns = elapsed_ns(start);

        let start = Instant::now();
        let refs = self
            .references
            .compute(s.torque_ref_nm, omega_el, &estimate.v_dq_v);
        let params = NmpcParams {
            omega_el_rad_s: omega_el,
            v_dq_v: estimate.v_dq_v,
            u_dc_v: m.u_dc_v,
        };
        let nmpc_refs = NmpcReferences {
            psi_ref_dq_wb: refs.psi_ref_dq_wb,
            u_ref_dq_v: refs.u_ref_dq_v,
        };
        let out = self
            .rti
            .feedback(&estimate.psi_for_control_dq_wb, &params, &nmpc_refs);
        let stage = output_stage(
            &out.u_dq_v,
            phi_el,
            omega_el,
            self.sampling_time_s,
            m.u_dc_v,
        );
        self.ekf.record_commanded_voltage(&stage.u_realised_dq_v);
        let status = if out.status.is_solved() {
            0
        } else {
            actuation_status::SOLVER_FAILED
        };
        let timing = StageTiming {
            ekf_ns,
            feedback_ns: elapsed_ns(start),
            preparation_ns: self.preparation_ns,
        };
        let qp_iterations = out.qp_iterations as u64;
        let qp_status = rti_status_code(out.status)
            | (estimate.status << 8)
            | if self.preparation_reset {
                QP_STATUS_PREPARATION_RESET
            } else {
                0
            };
        let state = ControllerState {
            seq: m.seq,
            i_meas_dq_a: i_meas.into(),
            psi_est_dq_wb: estimate.psi_corrected_dq_wb.into(),
            v_est_dq_v: estimate.v_dq_v.into(),
            i_ref_dq_a: refs.i_ref_dq_a.into(),
            psi_ref_dq_wb: refs.psi_ref_dq_wb.into(),
            u_ref_dq_v: refs.u_ref_dq_v.into(),
            u_cmd_dq_v: out.u_dq_v.into(),
            omega_el_rad_s: omega_el,
            u_dc_v: m.u_dc_v,
            qp_status,
            qp_iterations,
        };
        (
            stage.actuation(m.seq, &timing, qp_iterations, status),
            state,
        )
    }

    fn prepare(&mut self) {
        let start = Instant::now();
        let status = self.rti.prepare();
        self.preparation_reset = matches!(status, PrepareStatus::ReadyAfterReset(_));
        self.preparation_ns = elapsed_ns(start);
    }

    fn reset(&mut self) {
        self.ekf.reset();
        self.rti = self.initial_rti.clone();
        self.speed.reset();
        self.preparation_ns = 0;
        self.preparation_reset = false;
    }
}
