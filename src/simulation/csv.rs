//! Every cycle of a run as CSV: one header line (units in the column names), one row per
//! cycle `k`, numbers in Rust's shortest round-trip notation.
//!
//! Columns: the sampling instant and indices, the references, measured and true currents,
//! true and estimated fluxes, the disturbance estimate, the commanded dq voltage and its
//! magnitude, the measured DC-link voltage, the mean voltage applied over the previous
//! period, speed and torque, the QP outcome, the status flags (0/1) and the durations: the
//! controller's own stage durations (`ekf_ns`, `rti_feedback_ns` = references + QP + output
//! stage, `previous_preparation_ns` = the preparation before this sample) and the runner's
//! wall-clock durations of the `feedback` and `prepare` calls of this cycle.

use std::io::{self, Write};

use super::CycleRecord;

/// The header line (without the line break).
pub const HEADER: &str = "t_s,k,torque_ref_nm,i_ref_d_a,i_ref_q_a,i_meas_d_a,i_meas_q_a,\
i_d_a,i_q_a,psi_d_wb,psi_q_wb,psi_est_d_wb,psi_est_q_wb,v_est_d_v,v_est_q_v,\
u_cmd_d_v,u_cmd_q_v,u_cmd_abs_v,u_dc_v,u_applied_d_v,u_applied_q_v,omega_m_rad_s,\
torque_nm,current_error_a,qp_status,qp_iterations,solver_failed,outside_safety_hexagon,\
outside_disk,inverter_hexagon_limited,ekf_ns,rti_feedback_ns,previous_preparation_ns,\
feedback_call_ns,prepare_call_ns";

/// Writes [`HEADER`] and one row per record to `out`.
pub fn write_csv(records: &[CycleRecord], out: &mut impl Write) -> io::Result<()> {
    writeln!(out, "{HEADER}")?;
    for r in records {
        let (s, t, a) = (&r.state, &r.truth, &r.actuation);
        writeln!(
            out,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            t.t_s,
            r.measurement.seq,
            r.setpoint.torque_ref_nm,
            s.i_ref_dq_a[0],
            s.i_ref_dq_a[1],
            s.i_meas_dq_a[0],
            s.i_meas_dq_a[1],
            t.i_dq_a[0],
            t.i_dq_a[1],
            t.psi_dq_wb[0],
            t.psi_dq_wb[1],
            s.psi_est_dq_wb[0],
            s.psi_est_dq_wb[1],
            s.v_est_dq_v[0],
            s.v_est_dq_v[1],
            s.u_cmd_dq_v[0],
            s.u_cmd_dq_v[1],
            r.u_cmd_abs_v(),
            s.u_dc_v,
            t.u_applied_dq_v[0],
            t.u_applied_dq_v[1],
            t.omega_m_rad_s,
            t.torque_rsm_nm,
            r.current_error_a(),
            s.qp_status,
            s.qp_iterations,
            u8::from(r.solver_failed()),
            u8::from(r.outside_safety_hexagon()),
            u8::from(r.outside_disk()),
            u8::from(r.inverter_hexagon_limited()),
            a.ekf_ns,
            a.feedback_ns,
            a.preparation_ns,
            r.feedback_call_ns,
            r.prepare_call_ns,
        )?;
    }
    Ok(())
}
