//! Fixed-size samples exchanged between the plant, the controller and the recorder, and the
//! iceoryx2 plumbing that carries them between processes.
//!
//! Every sample type is `#[repr(C)]`, made of 8-byte fields only (so there is no padding),
//! `ZeroCopySend`, and carries a versioned type name. The same types are used in-process
//! (`simulate`, tests) and, over iceoryx2 services, between processes: the sample types are
//! the contract.
//!
//! Frames: `abc` phase quantities, `alpha_beta` stator-fixed (amplitude-invariant Clarke),
//! `dq` rotor-fixed (d = high-inductance axis). Angles in rad, times in ns of
//! CLOCK_MONOTONIC unless the field says otherwise.
//!
//! Modules:
//! - [`names`]: run ids, the [`Stream`]s and their service names (`rsm-hil/<run_id>/...`).
//! - [`services`]: the one place that creates nodes, services and ports with the QoS each
//!   stream needs ([`IpcNode`], [`Publisher`], [`Subscriber`], [`Notifier`], [`Listener`]).
//! - [`wait`]: how a real-time subscriber waits for its next sample ([`WaitStrategy`]).
//! - [`clock`]: CLOCK_MONOTONIC time and the absolute-deadline [`PeriodicClock`].
//! - [`realtime`]: SCHED_FIFO, mlockall and CPU affinity, degrading with a warning.
//! - [`stats`]: constant-memory latency histograms (p50/p99/p99.9/max).
//! - [`fixtures`]: deterministic samples for tests.

use iceoryx2::prelude::ZeroCopySend;

pub mod clock;
pub mod doorbell;
pub mod fixtures;
pub mod names;
pub mod progress;
pub mod realtime;
pub mod services;
pub mod stats;
pub mod wait;

pub use clock::{PeriodicClock, Tick, monotonic_now_ns};
pub use names::{RunId, ServiceNames, Stream, StreamSample};
pub use services::{IpcNode, Latest, Listener, Notifier, Publisher, Subscriber, SubscriberRole};
pub use stats::{LatencyHistogram, LatencySummary};
pub use wait::{WaitStrategy, Waiter, Wake};

/// A versioned type name. It is the iceoryx2 type name of the sample's services (so a
/// process built with another layout cannot connect) and the `type_name` of the sample's
/// MCAP channel.
pub trait SampleType: Copy + Default + 'static {
    /// Type name including its layout version, e.g. `rsm_hil::Measurement.v1`.
    const TYPE_NAME: &'static str;
}

/// What the I/O board delivers to the controller at the sampling instant of period k.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("rsm_hil::Measurement.v1")]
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
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("rsm_hil::Setpoint.v1")]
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
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("rsm_hil::Actuation.v1")]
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
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("rsm_hil::ControllerState.v1")]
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
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("rsm_hil::PlantTruth.v1")]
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

// The bits of each sample's deterministic numbers (`value_bits`), in field order, `f64` as
// `f64::to_bits`: what two runs of the same inputs must repeat exactly (the determinism
// tests and `simulate`'s record fingerprint compare them).

impl Measurement {
    /// Every field's bits, in field order.
    pub fn value_bits(&self) -> [u64; 8] {
        let [a, b, c] = self.i_abc_a.map(f64::to_bits);
        [
            self.seq,
            self.t_sample_ns,
            a,
            b,
            c,
            self.theta_m_rad.to_bits(),
            self.omega_m_rad_s.to_bits(),
            self.u_dc_v.to_bits(),
        ]
    }
}

impl Setpoint {
    /// Every field's bits, in field order.
    pub fn value_bits(&self) -> [u64; 3] {
        [
            self.seq,
            self.torque_ref_nm.to_bits(),
            self.speed_ref_rad_s.to_bits(),
        ]
    }
}

impl Actuation {
    /// The bits of every field except the controller's instants and stage durations
    /// (wall-clock measurements), in field order.
    pub fn value_bits(&self) -> [u64; 8] {
        let [ua, ub] = self.u_alpha_beta_v.map(f64::to_bits);
        let [da, db, dc] = self.duty_abc.map(f64::to_bits);
        [
            self.seq,
            ua,
            ub,
            da,
            db,
            dc,
            self.qp_iterations,
            self.status,
        ]
    }
}

impl ControllerState {
    /// Every field's bits, in field order.
    pub fn value_bits(&self) -> [u64; 19] {
        let pairs = [
            self.i_meas_dq_a,
            self.psi_est_dq_wb,
            self.v_est_dq_v,
            self.i_ref_dq_a,
            self.psi_ref_dq_wb,
            self.u_ref_dq_v,
            self.u_cmd_dq_v,
        ];
        let mut words = [0; 19];
        words[0] = self.seq;
        for (k, pair) in pairs.iter().enumerate() {
            words[1 + 2 * k] = pair[0].to_bits();
            words[2 + 2 * k] = pair[1].to_bits();
        }
        words[15] = self.omega_el_rad_s.to_bits();
        words[16] = self.u_dc_v.to_bits();
        words[17] = self.qp_status;
        words[18] = self.qp_iterations;
        words
    }
}

impl PlantTruth {
    /// Every field's bits, in field order.
    pub fn value_bits(&self) -> [u64; 13] {
        let f = f64::to_bits;
        [
            self.seq,
            f(self.t_s),
            f(self.i_dq_a[0]),
            f(self.i_dq_a[1]),
            f(self.psi_dq_wb[0]),
            f(self.psi_dq_wb[1]),
            f(self.torque_rsm_nm),
            f(self.torque_load_nm),
            f(self.omega_m_rad_s),
            f(self.theta_m_rad),
            f(self.u_dc_v),
            f(self.u_applied_dq_v[0]),
            f(self.u_applied_dq_v[1]),
        ]
    }
}

/// Flags of a cycle, bit flags in [`CycleTiming::flags`].
pub mod cycle_flags {
    /// No actuation for period k+1 had arrived when it started (turnaround over budget).
    pub const DEADLINE_MISSED: u64 = 1 << 0;
    /// The plant applied its fallback voltage over the period (the last voltage held, or the
    /// zero vector, as configured) instead of a fresh actuation.
    pub const HELD: u64 = 1 << 1;
    /// The plant is in the safe state (zero voltage vector, load machine torque off) after too
    /// many consecutive misses.
    pub const SAFE_STATE: u64 = 1 << 2;
}

/// The deadline monitor's record of cycle k, published by the plant when actuation k has
/// arrived (or its deadline has passed), or by the bridge when the board's report on ACT k
/// (in MEAS k+1) has arrived. All instants in ns of CLOCK_MONOTONIC; all durations in ns.
/// `turnaround_ns = wire_in_ns + transport_in_ns + ekf_ns + feedback_ns + (controller
/// overhead) + transport_out_ns + wire_out_ns`, the wire terms being zero without a bridge.
///
/// Version 2 appends the wire's fields (zero in an emulator run) to the 11 words of
/// version 1, which recordings of the previous version hold: their reader pads them with
/// zeros.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("rsm_hil::CycleTiming.v2")]
pub struct CycleTiming {
    /// Sequence number k of the sampling instant this cycle started with.
    pub seq: u64,
    /// Sampling instant of measurement k in ns (the plant's clock).
    pub t_sample_ns: u64,
    /// Controller receive instant of measurement k in ns (0 if it never answered).
    pub t_ctrl_rx_ns: u64,
    /// Controller send instant of actuation k in ns (0 if it never answered).
    pub t_ctrl_tx_ns: u64,
    /// Plant receive instant of actuation k in ns (0 if it never arrived).
    pub t_act_rx_ns: u64,
    /// Turnaround `t_act_rx_ns - t_sample_ns` in ns (0 if the actuation never arrived).
    pub turnaround_ns: u64,
    /// Transport plant -> controller, `t_ctrl_rx_ns - t_sample_ns`, in ns.
    pub transport_in_ns: u64,
    /// Duration of the controller's estimator (EKF) stage in ns, from the actuation.
    pub ekf_ns: u64,
    /// Duration of the controller's feedback stage in ns, from the actuation.
    pub feedback_ns: u64,
    /// Transport controller -> plant, `t_act_rx_ns - t_ctrl_tx_ns`, in ns.
    pub transport_out_ns: u64,
    /// Bit flags, see [`cycle_flags`].
    pub flags: u64,
    /// Wire board -> bridge in ns (estimated: half the wire's round trip; 0 without a bridge).
    pub wire_in_ns: u64,
    /// Wire bridge -> board in ns (estimated: half the wire's round trip; 0 without a bridge).
    pub wire_out_ns: u64,
    /// The board's status bits of the period after this cycle (wire protocol v1
    /// `board_status`: actuation held, late, trip, watchdog safe state, zeroed).
    pub board_status: u64,
    /// MEAS frames lost so far (sequence gaps not filled later), cumulative.
    pub frames_lost: u64,
    /// Frames received twice so far, cumulative.
    pub frames_duplicated: u64,
    /// Frames that arrived after a later one so far (dropped), cumulative.
    pub frames_reordered: u64,
    /// Datagrams with a bad CRC-32 so far, cumulative.
    pub frames_bad_crc: u64,
    /// Datagrams that are no valid frame otherwise (magic, version, length, kind), cumulative.
    pub frames_malformed: u64,
    /// Frames of another session or of a stale period so far, cumulative.
    pub frames_wrong_session: u64,
    /// ACTs that reached the board after their update instant so far (the board's count).
    pub acts_late: u64,
    /// Periods the board ran without their ACT so far, held or zeroed (the board's count).
    pub acts_missing: u64,
}

impl SampleType for CycleTiming {
    const TYPE_NAME: &'static str = "rsm_hil::CycleTiming.v2";
}

/// The type name of the previous layout of [`CycleTiming`] (its first 11 words), which
/// recordings of earlier versions hold.
pub const CYCLE_TIMING_V1_TYPE_NAME: &str = "rsm_hil::CycleTiming.v1";
/// Words of [`CYCLE_TIMING_V1_TYPE_NAME`]'s layout.
pub const CYCLE_TIMING_V1_WORDS: usize = 11;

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
        assert_eq!(size_of::<CycleTiming>(), 22 * 8);
    }

    /// The iceoryx2 type name (from `#[type_name]`) is the versioned [`SampleType::TYPE_NAME`].
    #[test]
    fn iceoryx2_type_names_are_the_versioned_names() {
        fn check<T: SampleType + ZeroCopySend>() {
            // SAFETY: `type_name` only returns the literal of the `#[type_name]` attribute.
            let iceoryx_name = unsafe { <T as ZeroCopySend>::type_name() };
            assert_eq!(iceoryx_name, T::TYPE_NAME);
        }
        check::<Measurement>();
        check::<Setpoint>();
        check::<Actuation>();
        check::<ControllerState>();
        check::<PlantTruth>();
        check::<CycleTiming>();
    }
}
