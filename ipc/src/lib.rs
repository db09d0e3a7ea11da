//! Fixed-size samples exchanged between the plant, the controller and the recorder, and the
//! iceoryx2 plumbing that carries them between processes.
//!
//! Every sample type is `#[repr(C)]`, made of 8-byte fields only (so there is no padding),
//! and carries a versioned type name; each is defined once, with [`sample_type!`], which
//! writes the struct and everything derived from its field list ([`sample_macro`]). The
//! same types are used in-process (`simulate`, tests) and, over iceoryx2 services, between
//! processes: the sample types are the contract.
//!
//! # Features
//!
//! - `transport` (default): iceoryx2 and the modules that need it ([`names`], [`services`],
//!   [`wait`], [`doorbell`], [`progress`]), and `ZeroCopySend` for the sample types. Without
//!   it the crate is the contract alone (sample types, [`fixtures`], [`clock`],
//!   [`realtime`], [`stats`]): what the plant model and the controllers depend on
//!   (`default-features = false`), so they do not compile iceoryx2.
//!
//! Frames: `abc` phase quantities, `alpha_beta` stator-fixed (amplitude-invariant Clarke),
//! `dq` rotor-fixed (d = high-inductance axis). Angles in rad, times in ns of
//! CLOCK_MONOTONIC unless the field says otherwise.
//!
//! Modules:
//! - [`sample_macro`]: the one definition of a sample type, its field table and words.
//! - [`names`]: run ids, the [`Stream`]s and their service names (`rsm-hil/<run_id>/...`).
//! - [`services`]: the one place that creates nodes, services and ports with the QoS each
//!   stream needs ([`IpcNode`], [`Publisher`], [`Subscriber`], [`Notifier`], [`Listener`]).
//! - [`wait`]: how a real-time subscriber waits for its next sample ([`WaitStrategy`]).
//! - [`clock`]: CLOCK_MONOTONIC time and the absolute-deadline [`PeriodicClock`].
//! - [`realtime`]: SCHED_FIFO, mlockall and CPU affinity, degrading with a warning.
//! - [`stats`]: constant-memory latency histograms (p50/p99/p99.9/max).
//! - [`fixtures`]: deterministic samples for tests.

pub mod clock;
#[cfg(feature = "transport")]
pub mod doorbell;
pub mod fixtures;
#[cfg(feature = "transport")]
pub mod names;
#[cfg(feature = "transport")]
pub mod progress;
pub mod realtime;
pub mod sample_macro;
#[cfg(feature = "transport")]
pub mod services;
pub mod stats;
#[cfg(feature = "transport")]
pub mod wait;

pub use clock::{PeriodicClock, Tick, monotonic_now_ns};
#[cfg(feature = "transport")]
pub use names::{RunId, ServiceNames, Stream, StreamSample};
pub use sample_macro::{FieldInfo, FieldKind, FieldType, Word};
#[cfg(feature = "transport")]
pub use services::{IpcNode, Latest, Listener, Notifier, Publisher, Subscriber, SubscriberRole};
pub use stats::{LatencyHistogram, LatencySummary};
#[cfg(feature = "transport")]
pub use wait::{WaitStrategy, Waiter, Wake};

/// What [`sample_type!`] expands to refers to; not part of the API.
#[doc(hidden)]
pub mod __private {
    #[cfg(feature = "transport")]
    pub use iceoryx2::prelude::ZeroCopySend;
}

/// A sample type, as [`sample_type!`] defines it: its versioned type name, its fields and its
/// words.
///
/// The type name is the iceoryx2 type name of the sample's services (so a process built with
/// another layout cannot connect) and the `type_name` of the sample's MCAP channel. The
/// field table and the words are what the recording's schema and encoding, the replay's
/// compared fields and the fixtures are built from, so they follow the one definition.
pub trait SampleType: Copy + Default + PartialEq + core::fmt::Debug + 'static {
    /// Type name including its layout version, e.g. `rsm_hil::Measurement.v1`.
    const TYPE_NAME: &'static str;
    /// The fields, in layout order.
    const FIELDS: &'static [FieldInfo];
    /// Number of 8-byte words (the struct's size / 8; the sum of the fields' words).
    const WORDS: usize = size_of::<Self>() / 8;

    /// Calls `f` with every word, in layout order.
    fn for_each_word(&self, f: impl FnMut(Word));
    /// Word `index` in layout order, `None` from [`SampleType::WORDS`] on.
    fn word(&self, index: usize) -> Option<Word>;
    /// The sample of the words (bits) in layout order; `None` if there are fewer than
    /// [`SampleType::WORDS`] (words after those are not read).
    fn from_words(words: impl IntoIterator<Item = u64>) -> Option<Self>;
}

/// The sequence number of a sample, `seq` (its first word), as [`sample_type!`] implements
/// it for every sample type: what the recorder counts losses by and the live view decimates
/// by.
///
/// (A trait of its own rather than a method of [`SampleType`] while the recorder still has
/// a local trait of the same name and method: both as bounds of one type parameter would
/// make `seq()` ambiguous. Once that one is replaced by this, it can become a supertrait of
/// [`SampleType`].)
pub trait Sequenced {
    /// The sample's `seq`.
    fn seq(&self) -> u64;
}

sample_type! {
    /// What the I/O board delivers to the controller at the sampling instant of period k.
    pub struct Measurement as "rsm_hil::Measurement.v1" {
        /// Sequence number k of the sampling instant (period index), starting at 0.
        seq: u64 [""],
        /// Sampling instant in ns (CLOCK_MONOTONIC in a HIL run; simulated time in lockstep).
        t_sample_ns: u64 ["ns"],
        /// Sampled phase currents (a, b, c) in A, at the period boundary in the zero vector.
        i_abc_a: [f64; 3] ["A"],
        /// Encoder angle of the rotor, mechanical, in rad, wrapped to [0, 2*pi).
        theta_m_rad: f64 ["rad"],
        /// Measured mechanical speed in rad/s.
        omega_m_rad_s: f64 ["rad/s"],
        /// Measured DC-link voltage in V.
        u_dc_v: f64 ["V"],
    }
}

sample_type! {
    /// The operator's or the scenario's commands for period k.
    pub struct Setpoint as "rsm_hil::Setpoint.v1" {
        /// Sequence number k of the period this setpoint applies to.
        seq: u64 [""],
        /// RSM torque reference in N*m.
        torque_ref_nm: f64 ["N*m"],
        /// Load-machine speed reference in rad/s (mechanical).
        speed_ref_rad_s: f64 ["rad/s"],
    }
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

sample_type! {
    /// What the controller sends to the I/O board in answer to measurement k; it is applied
    /// over period k+1 (eq. 11).
    pub struct Actuation as "rsm_hil::Actuation.v1" {
        /// Sequence number of the measurement this actuation answers.
        seq: u64 [""],
        /// Stator voltage reference (alpha, beta) in V.
        u_alpha_beta_v: [f64; 2] ["V"],
        /// Duty cycles of the three inverter legs (a, b, c) in [0, 1], centre-aligned PWM.
        duty_abc: [f64; 3] [""],
        /// Controller receive instant of the measurement in ns.
        t_ctrl_rx_ns: u64 ["ns", wall_clock],
        /// Controller send instant of this actuation in ns.
        t_ctrl_tx_ns: u64 ["ns", wall_clock],
        /// Duration of the estimator (EKF) stage in ns.
        ekf_ns: u64 ["ns", wall_clock],
        /// Duration of the feedback stage (insert estimate, solve the QP) in ns.
        feedback_ns: u64 ["ns", wall_clock],
        /// Duration of the previous cycle's preparation stage in ns.
        preparation_ns: u64 ["ns", wall_clock],
        /// QP iterations (active-set changes) of the feedback solve.
        qp_iterations: u64 [""],
        /// Bit flags, see [`actuation_status`].
        status: u64 [""],
    }
}

sample_type! {
    /// The controller's internal state after the feedback of period k (telemetry).
    pub struct ControllerState as "rsm_hil::ControllerState.v1" {
        /// Sequence number of the measurement this state belongs to.
        seq: u64 [""],
        /// Measured current in the rotor frame (d, q) in A.
        i_meas_dq_a: [f64; 2] ["A"],
        /// Estimated flux linkage (d, q) in Wb (EKF; the FEM flux of the measured current for PI).
        psi_est_dq_wb: [f64; 2] ["Wb"],
        /// Estimated additive voltage disturbance v (d, q) in V (eq. 17; zero for PI).
        v_est_dq_v: [f64; 2] ["V"],
        /// Current reference (d, q) in A (MTPA).
        i_ref_dq_a: [f64; 2] ["A"],
        /// Flux reference (d, q) in Wb.
        psi_ref_dq_wb: [f64; 2] ["Wb"],
        /// Steady-state voltage reference (d, q) in V.
        u_ref_dq_v: [f64; 2] ["V"],
        /// Commanded voltage (d, q) in V, in the frame of the sampling instant.
        u_cmd_dq_v: [f64; 2] ["V"],
        /// Electrical speed used by the controller in rad/s.
        omega_el_rad_s: f64 ["rad/s"],
        /// Measured DC-link voltage used for the constraints in V.
        u_dc_v: f64 ["V"],
        /// QP status code of the feedback solve (0 = optimal; controller specific otherwise).
        qp_status: u64 [""],
        /// QP iterations of the feedback solve.
        qp_iterations: u64 [""],
    }
}

sample_type! {
    /// The plant emulator's true state at the sampling instant of period k (not available on a
    /// real bench; recorded for evaluation).
    pub struct PlantTruth as "rsm_hil::PlantTruth.v1" {
        /// Sequence number k of the sampling instant.
        seq: u64 [""],
        /// Simulated time of the sampling instant in s.
        t_s: f64 ["s"],
        /// True stator current (d, q) in A.
        i_dq_a: [f64; 2] ["A"],
        /// True stator flux linkage (d, q) in Wb.
        psi_dq_wb: [f64; 2] ["Wb"],
        /// RSM electromagnetic torque in N*m (eq. 2).
        torque_rsm_nm: f64 ["N*m"],
        /// Load-machine (PMSM) torque in N*m.
        torque_load_nm: f64 ["N*m"],
        /// Mechanical speed in rad/s.
        omega_m_rad_s: f64 ["rad/s"],
        /// Mechanical rotor angle in rad, wrapped to [0, 2*pi).
        theta_m_rad: f64 ["rad"],
        /// DC-link voltage in V.
        u_dc_v: f64 ["V"],
        /// Voltage applied to the RSM over the period that ends at this instant, averaged, in
        /// the rotor frame (d, q) in V.
        u_applied_dq_v: [f64; 2] ["V"],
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

sample_type! {
    /// The deadline monitor's record of cycle k, published by the plant when actuation k has
    /// arrived (or its deadline has passed), or by the bridge when the board's report on ACT k
    /// (in MEAS k+1) has arrived. All instants in ns of CLOCK_MONOTONIC; all durations in ns.
    /// `turnaround_ns = wire_in_ns + transport_in_ns + ekf_ns + feedback_ns + (controller
    /// overhead) + transport_out_ns + wire_out_ns`, the wire terms being zero without a bridge.
    ///
    /// Version 2 appends the wire's fields (zero in an emulator run) to the 11 words of
    /// version 1, which recordings of the previous version hold: their reader pads them with
    /// zeros.
    ///
    /// Its instants and durations are wall-clock measurements: its `value_bits` hold the
    /// sequence number, the flags and the counters only.
    pub struct CycleTiming as "rsm_hil::CycleTiming.v2" {
        /// Sequence number k of the sampling instant this cycle started with.
        seq: u64 [""],
        /// Sampling instant of measurement k in ns (the plant's clock).
        t_sample_ns: u64 ["ns", wall_clock],
        /// Controller receive instant of measurement k in ns (0 if it never answered).
        t_ctrl_rx_ns: u64 ["ns", wall_clock],
        /// Controller send instant of actuation k in ns (0 if it never answered).
        t_ctrl_tx_ns: u64 ["ns", wall_clock],
        /// Plant receive instant of actuation k in ns (0 if it never arrived).
        t_act_rx_ns: u64 ["ns", wall_clock],
        /// Turnaround `t_act_rx_ns - t_sample_ns` in ns (0 if the actuation never arrived).
        turnaround_ns: u64 ["ns", wall_clock],
        /// Transport plant -> controller, `t_ctrl_rx_ns - t_sample_ns`, in ns.
        transport_in_ns: u64 ["ns", wall_clock],
        /// Duration of the controller's estimator (EKF) stage in ns, from the actuation.
        ekf_ns: u64 ["ns", wall_clock],
        /// Duration of the controller's feedback stage in ns, from the actuation.
        feedback_ns: u64 ["ns", wall_clock],
        /// Transport controller -> plant, `t_act_rx_ns - t_ctrl_tx_ns`, in ns.
        transport_out_ns: u64 ["ns", wall_clock],
        /// Bit flags, see [`cycle_flags`].
        flags: u64 [""],
        /// Wire board -> bridge in ns (estimated: half the wire's round trip; 0 without a bridge).
        wire_in_ns: u64 ["ns", wall_clock],
        /// Wire bridge -> board in ns (estimated: half the wire's round trip; 0 without a bridge).
        wire_out_ns: u64 ["ns", wall_clock],
        /// The board's status bits of the period after this cycle (wire protocol v1
        /// `board_status`: actuation held, late, trip, watchdog safe state, zeroed).
        board_status: u64 [""],
        /// MEAS frames lost so far (sequence gaps not filled later), cumulative.
        frames_lost: u64 [""],
        /// Frames received twice so far, cumulative.
        frames_duplicated: u64 [""],
        /// Frames that arrived after a later one so far (dropped), cumulative.
        frames_reordered: u64 [""],
        /// Datagrams with a bad CRC-32 so far, cumulative.
        frames_bad_crc: u64 [""],
        /// Datagrams that are no valid frame otherwise (magic, version, length, kind), cumulative.
        frames_malformed: u64 [""],
        /// Frames of another session or of a stale period so far, cumulative.
        frames_wrong_session: u64 [""],
        /// ACTs that reached the board after their update instant so far (the board's count).
        acts_late: u64 [""],
        /// Periods the board ran without their ACT so far, held or zeroed (the board's count).
        acts_missing: u64 [""],
    }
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

    /// The iceoryx2 type name is the versioned [`SampleType::TYPE_NAME`].
    #[cfg(feature = "transport")]
    #[test]
    fn iceoryx2_type_names_are_the_versioned_names() {
        use iceoryx2::prelude::ZeroCopySend;
        fn check<T: SampleType + ZeroCopySend>() {
            // SAFETY: `type_name` only returns the sample type's `TYPE_NAME`.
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
