//! The deadline monitor's decision at the start of each period (architecture §2).
//!
//! ```text
//! t_sample --(transport in)--> t_ctrl_rx --(EKF, feedback)--> t_ctrl_tx --(transport out)--> t_act_rx
//! turnaround = t_act_rx - t_sample
//! ```
//!
//! When period k+1 starts, the plant closes cycle k: if actuation k has arrived it is
//! applied over period k+1 (eq. 11); a turnaround over the budget flags the cycle
//! `DEADLINE_MISSED`. If it has not arrived, the cycle is a miss (`DEADLINE_MISSED | HELD`):
//! the plant holds the last voltage or applies the zero vector (`run.miss_policy`); after
//! `run.max_consecutive_misses` consecutive misses, or at once when the controller process
//! is known to be gone, it goes to the safe state (`SAFE_STATE`: zero voltage vector, load
//! machine torque off) and the run stops with an error.

use rsm_config::MissPolicy;
use rsm_ipc::{Actuation, CycleTiming, cycle_flags};

/// An actuation as the plant received it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Received {
    /// The actuation.
    pub actuation: Actuation,
    /// When the plant received it, in ns (CLOCK_MONOTONIC).
    pub t_act_rx_ns: u64,
}

/// What the plant applies over the next period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Apply {
    /// The fresh actuation.
    Fresh(Actuation),
    /// The last applied actuation again.
    Hold,
    /// The zero voltage vector.
    Zero,
    /// The safe state: zero voltage vector, load machine torque off; the run stops.
    SafeState,
}

/// Why the safe state was entered.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SafeStateCause {
    /// `max_consecutive_misses` consecutive cycles without an actuation.
    ConsecutiveMisses(u64),
    /// The controller process has exited.
    ControllerGone,
}

/// The deadline monitor of a run.
#[derive(Debug, Clone)]
pub struct DeadlineMonitor {
    budget_ns: u64,
    policy: MissPolicy,
    max_consecutive_misses: u64,
    consecutive_misses: u64,
    deadline_misses: u64,
    fallback_periods: u64,
    safe_state: Option<SafeStateCause>,
}

impl DeadlineMonitor {
    /// A monitor with a turnaround budget of `budget_ns`.
    pub fn new(budget_ns: u64, policy: MissPolicy, max_consecutive_misses: u64) -> Self {
        Self {
            budget_ns,
            policy,
            max_consecutive_misses: max_consecutive_misses.max(1),
            consecutive_misses: 0,
            deadline_misses: 0,
            fallback_periods: 0,
            safe_state: None,
        }
    }

    /// Closes cycle `seq`, whose measurement was published at `t_sample_ns`, with the
    /// actuation `received` for it (if it arrived); `controller_gone` says the controller
    /// process is known to have exited. Returns the cycle's timing record and what to apply
    /// over the next period. Never allocates.
    pub fn close_cycle(
        &mut self,
        seq: u64,
        t_sample_ns: u64,
        received: Option<Received>,
        controller_gone: bool,
    ) -> (CycleTiming, Apply) {
        let mut timing = CycleTiming {
            seq,
            t_sample_ns,
            ..CycleTiming::default()
        };
        let apply = match received {
            Some(r) => {
                let a = &r.actuation;
                timing.t_ctrl_rx_ns = a.t_ctrl_rx_ns;
                timing.t_ctrl_tx_ns = a.t_ctrl_tx_ns;
                timing.t_act_rx_ns = r.t_act_rx_ns;
                timing.turnaround_ns = r.t_act_rx_ns.saturating_sub(t_sample_ns);
                timing.transport_in_ns = a.t_ctrl_rx_ns.saturating_sub(t_sample_ns);
                timing.ekf_ns = a.ekf_ns;
                timing.feedback_ns = a.feedback_ns;
                timing.transport_out_ns = r.t_act_rx_ns.saturating_sub(a.t_ctrl_tx_ns);
                if timing.turnaround_ns > self.budget_ns {
                    timing.flags |= cycle_flags::DEADLINE_MISSED;
                    self.deadline_misses += 1;
                }
                self.consecutive_misses = 0;
                Apply::Fresh(r.actuation)
            }
            None => {
                timing.flags |= cycle_flags::DEADLINE_MISSED | cycle_flags::HELD;
                self.deadline_misses += 1;
                self.fallback_periods += 1;
                self.consecutive_misses += 1;
                if controller_gone {
                    self.safe_state = Some(SafeStateCause::ControllerGone);
                } else if self.consecutive_misses >= self.max_consecutive_misses {
                    self.safe_state =
                        Some(SafeStateCause::ConsecutiveMisses(self.consecutive_misses));
                }
                if self.safe_state.is_some() {
                    timing.flags |= cycle_flags::SAFE_STATE;
                    Apply::SafeState
                } else {
                    match self.policy {
                        MissPolicy::Hold => Apply::Hold,
                        MissPolicy::Zero => Apply::Zero,
                    }
                }
            }
        };
        (timing, apply)
    }

    /// Cycles flagged `DEADLINE_MISSED` so far.
    pub fn deadline_misses(&self) -> u64 {
        self.deadline_misses
    }

    /// Periods run on the fallback voltage so far.
    pub fn fallback_periods(&self) -> u64 {
        self.fallback_periods
    }

    /// Why the safe state was entered, if it was.
    pub fn safe_state(&self) -> Option<SafeStateCause> {
        self.safe_state
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rsm_ipc::fixtures::Fixture;

    fn received(seq: u64, t_sample: u64, rx: u64, tx: u64, act_rx: u64) -> Received {
        Received {
            actuation: Actuation {
                t_ctrl_rx_ns: t_sample + rx,
                t_ctrl_tx_ns: t_sample + tx,
                ..Actuation::fixture(seq)
            },
            t_act_rx_ns: t_sample + act_rx,
        }
    }

    fn timing(seq: u64, flags: u64) -> CycleTiming {
        CycleTiming {
            seq,
            flags,
            ..CycleTiming::default()
        }
    }

    #[test]
    fn a_timely_actuation_is_applied_with_its_breakdown() {
        let mut m = DeadlineMonitor::new(250_000, MissPolicy::Hold, 3);
        let r = received(7, 1_000_000, 3_000, 40_000, 45_000);
        let (t, apply) = m.close_cycle(7, 1_000_000, Some(r), false);
        assert_eq!(apply, Apply::Fresh(r.actuation));
        assert_eq!(t.seq, 7);
        assert_eq!(t.turnaround_ns, 45_000);
        assert_eq!(t.transport_in_ns, 3_000);
        assert_eq!(t.transport_out_ns, 5_000);
        assert_eq!(t.ekf_ns, r.actuation.ekf_ns);
        assert_eq!(t.feedback_ns, r.actuation.feedback_ns);
        assert_eq!(t.flags, 0);
        assert_eq!(m.deadline_misses(), 0);
    }

    #[test]
    fn a_late_actuation_is_applied_and_flagged() {
        let mut m = DeadlineMonitor::new(250_000, MissPolicy::Hold, 3);
        let r = received(1, 0, 1_000, 2_000, 260_000);
        let (t, apply) = m.close_cycle(1, 0, Some(r), false);
        assert_eq!(apply, Apply::Fresh(r.actuation));
        assert_eq!(t.flags, cycle_flags::DEADLINE_MISSED);
        assert_eq!(m.deadline_misses(), 1);
        assert_eq!(m.fallback_periods(), 0);
    }

    #[test]
    fn misses_fall_back_by_policy_then_reach_the_safe_state() {
        for (policy, fallback) in [
            (MissPolicy::Hold, Apply::Hold),
            (MissPolicy::Zero, Apply::Zero),
        ] {
            let mut m = DeadlineMonitor::new(250_000, policy, 3);
            let held = cycle_flags::DEADLINE_MISSED | cycle_flags::HELD;
            assert_eq!(
                m.close_cycle(0, 0, None, false),
                (timing(0, held), fallback)
            );
            assert_eq!(m.close_cycle(1, 9, None, false).1, fallback);
            // a fresh actuation resets the count
            let r = received(2, 0, 1, 2, 3);
            assert_eq!(
                m.close_cycle(2, 0, Some(r), false).1,
                Apply::Fresh(r.actuation)
            );
            assert_eq!(m.close_cycle(3, 0, None, false).1, fallback);
            assert_eq!(m.close_cycle(4, 0, None, false).1, fallback);
            let (t, apply) = m.close_cycle(5, 0, None, false);
            assert_eq!(apply, Apply::SafeState);
            assert_eq!(t.flags, held | cycle_flags::SAFE_STATE);
            assert_eq!(m.safe_state(), Some(SafeStateCause::ConsecutiveMisses(3)));
            assert_eq!((m.deadline_misses(), m.fallback_periods()), (5, 5));
        }
    }

    #[test]
    fn a_gone_controller_means_the_safe_state_at_the_first_miss() {
        let mut m = DeadlineMonitor::new(250_000, MissPolicy::Hold, 10);
        let (t, apply) = m.close_cycle(4, 0, None, true);
        assert_eq!(apply, Apply::SafeState);
        assert_ne!(t.flags & cycle_flags::SAFE_STATE, 0);
        assert_eq!(m.safe_state(), Some(SafeStateCause::ControllerGone));
    }
}
