//! Deterministic samples for tests: sample `k` of every type has every field set to a
//! distinct value that depends on `k` (so a swapped, dropped or shifted field, or a sample
//! of another `k`, never compares equal).

use crate::{Actuation, ControllerState, CycleTiming, Measurement, PlantTruth, Setpoint};

/// A deterministic test sample with sequence number `k`.
pub trait Fixture: Sized {
    /// Sample `k`: `seq = k`, every other field distinct and depending on `k`.
    fn fixture(k: u64) -> Self;
}

/// Field `i` of sample `k` as f64: distinct per field and per sample, not a round number.
fn f(k: u64, i: u32) -> f64 {
    (k as f64) * 1.000_1 + f64::from(i) * 0.37 - 5.0
}

/// Field `i` of sample `k` as u64.
fn u(k: u64, i: u64) -> u64 {
    k * 1_000 + i
}

impl Fixture for Measurement {
    fn fixture(k: u64) -> Self {
        Self {
            seq: k,
            t_sample_ns: u(k, 1),
            i_abc_a: [f(k, 2), f(k, 3), f(k, 4)],
            theta_m_rad: f(k, 5),
            omega_m_rad_s: f(k, 6),
            u_dc_v: f(k, 7),
        }
    }
}

impl Fixture for Setpoint {
    fn fixture(k: u64) -> Self {
        Self {
            seq: k,
            torque_ref_nm: f(k, 1),
            speed_ref_rad_s: f(k, 2),
        }
    }
}

impl Fixture for Actuation {
    fn fixture(k: u64) -> Self {
        Self {
            seq: k,
            u_alpha_beta_v: [f(k, 1), f(k, 2)],
            duty_abc: [f(k, 3), f(k, 4), f(k, 5)],
            t_ctrl_rx_ns: u(k, 6),
            t_ctrl_tx_ns: u(k, 7),
            ekf_ns: u(k, 8),
            feedback_ns: u(k, 9),
            preparation_ns: u(k, 10),
            qp_iterations: u(k, 11),
            status: u(k, 12),
        }
    }
}

impl Fixture for ControllerState {
    fn fixture(k: u64) -> Self {
        Self {
            seq: k,
            i_meas_dq_a: [f(k, 1), f(k, 2)],
            psi_est_dq_wb: [f(k, 3), f(k, 4)],
            v_est_dq_v: [f(k, 5), f(k, 6)],
            i_ref_dq_a: [f(k, 7), f(k, 8)],
            psi_ref_dq_wb: [f(k, 9), f(k, 10)],
            u_ref_dq_v: [f(k, 11), f(k, 12)],
            u_cmd_dq_v: [f(k, 13), f(k, 14)],
            omega_el_rad_s: f(k, 15),
            u_dc_v: f(k, 16),
            qp_status: u(k, 17),
            qp_iterations: u(k, 18),
        }
    }
}

impl Fixture for PlantTruth {
    fn fixture(k: u64) -> Self {
        Self {
            seq: k,
            t_s: f(k, 1),
            i_dq_a: [f(k, 2), f(k, 3)],
            psi_dq_wb: [f(k, 4), f(k, 5)],
            torque_rsm_nm: f(k, 6),
            torque_load_nm: f(k, 7),
            omega_m_rad_s: f(k, 8),
            theta_m_rad: f(k, 9),
            u_dc_v: f(k, 10),
            u_applied_dq_v: [f(k, 11), f(k, 12)],
        }
    }
}

impl Fixture for CycleTiming {
    fn fixture(k: u64) -> Self {
        Self {
            seq: k,
            t_sample_ns: u(k, 1),
            t_ctrl_rx_ns: u(k, 2),
            t_ctrl_tx_ns: u(k, 3),
            t_act_rx_ns: u(k, 4),
            turnaround_ns: u(k, 5),
            transport_in_ns: u(k, 6),
            ekf_ns: u(k, 7),
            feedback_ns: u(k, 8),
            transport_out_ns: u(k, 9),
            flags: u(k, 10),
            wire_in_ns: u(k, 11),
            wire_out_ns: u(k, 12),
            board_status: u(k, 13),
            frames_lost: u(k, 14),
            frames_duplicated: u(k, 15),
            frames_reordered: u(k, 16),
            frames_bad_crc: u(k, 17),
            frames_malformed: u(k, 18),
            frames_wrong_session: u(k, 19),
            acts_late: u(k, 20),
            acts_missing: u(k, 21),
        }
    }
}
