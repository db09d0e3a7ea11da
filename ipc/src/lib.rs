//! Fixed-size samples exchanged between the plant, the controller and the recorder.
//!
//! Every type is `#[repr(C)]`, made of 8-byte fields only (so there is no padding), and
//! carries a versioned type name. The same types are used in-process (`simulate`, tests)
//! and, over iceoryx2 services, between processes: the sample types are the contract.
//!
//! Frames: `abc` phase quantities, `alpha_beta` stator-fixed (amplitude-invariant Clarke),
//! `dq` rotor-fixed (d = high-inductance axis). Angles in rad, times in ns of
//! CLOCK_MONOTONIC unless the field says otherwise.

/// A versioned type name, used as the iceoryx2 type name and as the MCAP schema name.
pub trait SampleType: Copy + Default + 'static {
    /// Type name including its layout version, e.g. `rsm_hil::Measurement.v1`.
    const TYPE_NAME: &'static str;
}

/// What the I/O board delivers to the controller at the sampling instant of period k.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Measurement {
    /// Sequence number k of the sampling instant (period index), starting at 0.
    pub seq: u64,
    /// Sampling instant in ns (CLOCK_MONOTONIC in a HIL run; simulated time in lockstep).
    pub t_sample_ns: u64,
    /// Sampled phase currents (a, b, c) in A, at the period boundary in the zero vector.
    pub i_abc_a: [f64; 3],
    /// Encoder angle of the rotor, mechanical, in rad, wrapped to [0, 2*pi).
    pub theta_m_rad: f64,
    /// Measured mechanical speed in rad/s.
    pub omega_m_rad_s: f64,
    /// Measured DC-link voltage in V.
    pub u_dc_v: f64,
}

impl SampleType for Measurement {
    const TYPE_NAME: &'static str = "rsm_hil::Measurement.v1";
}

/// The operator's or the scenario's commands for period k.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Setpoint {
    /// Sequence number k of the period this setpoint applies to.
    pub seq: u64,
    /// RSM torque reference in N*m.
    pub torque_ref_nm: f64,
    /// Load-machine speed reference in rad/s (mechanical).
    pub speed_ref_rad_s: f64,
}

impl SampleType for Setpoint {
    const TYPE_NAME: &'static str = "rsm_hil::Setpoint.v1";
}

/// Status of an actuation, bit flags in [`Actuation::status`].
pub mod actuation_status {
    /// The controller's solver failed; the actuation is the safe fallback.
    pub const SOLVER_FAILED: u64 = 1 << 0;
    /// The voltage reference was outside the inverter hexagon and was scaled back to it.
    pub const HEXAGON_LIMITED: u64 = 1 << 1;
    /// The voltage reference was outside the disk of radius u_dc/sqrt(3).
    pub const OUTSIDE_DISK: u64 = 1 << 2;
}

/// What the controller sends to the I/O board in answer to measurement k; it is applied
/// over period k+1 (eq. 11).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Actuation {
    /// Sequence number of the measurement this actuation answers.
    pub seq: u64,
    /// Stator voltage reference (alpha, beta) in V.
    pub u_alpha_beta_v: [f64; 2],
    /// Duty cycles of the three inverter legs (a, b, c) in [0, 1], centre-aligned PWM.
    pub duty_abc: [f64; 3],
    /// Controller receive instant of the measurement in ns.
    pub t_ctrl_rx_ns: u64,
    /// Controller send instant of this actuation in ns.
    pub t_ctrl_tx_ns: u64,
    /// Duration of the estimator (EKF) stage in ns.
    pub ekf_ns: u64,
    /// Duration of the feedback stage (insert estimate, solve the QP) in ns.
    pub feedback_ns: u64,
    /// Duration of the previous cycle's preparation stage in ns.
    pub preparation_ns: u64,
    /// QP iterations (active-set changes) of the feedback solve.
    pub qp_iterations: u64,
    /// Bit flags, see [`actuation_status`].
    pub status: u64,
}

impl SampleType for Actuation {
    const TYPE_NAME: &'static str = "rsm_hil::Actuation.v1";
}

/// The controller's internal state after the feedback of period k (telemetry).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ControllerState {
    /// Sequence number of the measurement this state belongs to.
    pub seq: u64,
    /// Measured current in the rotor frame (d, q) in A.
    pub i_meas_dq_a: [f64; 2],
    /// Estimated flux linkage (d, q) in Wb (EKF; the FEM flux of the measured current for PI).
    pub psi_est_dq_wb: [f64; 2],
    /// Estimated additive voltage disturbance v (d, q) in V (eq. 17; zero for PI).
    pub v_est_dq_v: [f64; 2],
    /// Current reference (d, q) in A (MTPA).
    pub i_ref_dq_a: [f64; 2],
    /// Flux reference (d, q) in Wb.
    pub psi_ref_dq_wb: [f64; 2],
    /// Steady-state voltage reference (d, q) in V.
    pub u_ref_dq_v: [f64; 2],
    /// Commanded voltage (d, q) in V, in the frame of the sampling instant.
    pub u_cmd_dq_v: [f64; 2],
    /// Electrical speed used by the controller in rad/s.
    pub omega_el_rad_s: f64,
    /// Measured DC-link voltage used for the constraints in V.
    pub u_dc_v: f64,
    /// QP status code of the feedback solve (0 = optimal; controller specific otherwise).
    pub qp_status: u64,
    /// QP iterations of the feedback solve.
    pub qp_iterations: u64,
}

impl SampleType for ControllerState {
    const TYPE_NAME: &'static str = "rsm_hil::ControllerState.v1";
}

/// The plant emulator's true state at the sampling instant of period k (not available on a
/// real bench; recorded for evaluation).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PlantTruth {
    /// Sequence number k of the sampling instant.
    pub seq: u64,
    /// Simulated time of the sampling instant in s.
    pub t_s: f64,
    /// True stator current (d, q) in A.
    pub i_dq_a: [f64; 2],
    /// True stator flux linkage (d, q) in Wb.
    pub psi_dq_wb: [f64; 2],
    /// RSM electromagnetic torque in N*m (eq. 2).
    pub torque_rsm_nm: f64,
    /// Load-machine (PMSM) torque in N*m.
    pub torque_load_nm: f64,
    /// Mechanical speed in rad/s.
    pub omega_m_rad_s: f64,
    /// Mechanical rotor angle in rad, wrapped to [0, 2*pi).
    pub theta_m_rad: f64,
    /// DC-link voltage in V.
    pub u_dc_v: f64,
    /// Voltage applied to the RSM over the period that ends at this instant, averaged, in
    /// the rotor frame (d, q) in V.
    pub u_applied_dq_v: [f64; 2],
}

impl SampleType for PlantTruth {
    const TYPE_NAME: &'static str = "rsm_hil::PlantTruth.v1";
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Sizes equal the sum of the 8-byte fields: no padding anywhere.
    #[test]
    fn sample_types_have_no_padding() {
        assert_eq!(size_of::<Measurement>(), 8 * 8);
        assert_eq!(size_of::<Setpoint>(), 3 * 8);
        assert_eq!(size_of::<Actuation>(), 13 * 8);
        assert_eq!(size_of::<ControllerState>(), 19 * 8);
        assert_eq!(size_of::<PlantTruth>(), 13 * 8);
    }
}
