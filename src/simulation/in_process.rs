//! The controller side of `simulate`: a [`PlantLink`] whose peer is a controller called in
//! place, so that `simulate` runs the one plant-side cycle of [`crate::hil::cycle`] as the
//! `plant` process does, without processes, services or clocks.
//!
//! Sample k published is answered at once, as the `controller` process answers it:
//! [`feedback`](rsm_controller::CurrentController::feedback) (actuation `a_k`), then
//! [`prepare`](rsm_controller::CurrentController::prepare) (RTI preparation of sample
//! `k+1`). The link keeps what happened in the cycle as its [`CycleRecord`].

use std::time::Instant;

use rsm_controller::actuation::elapsed_ns;
use rsm_controller::{Controller, CurrentController};
use rsm_ipc::{Actuation, CycleTiming, Measurement, PlantTruth, Setpoint, monotonic_now_ns};

use super::CycleRecord;
use crate::hil::monitor::Received;
use crate::hil::plant::{PlantLink, PlantProcessError};

/// The in-process link (module documentation).
#[derive(Debug, Clone)]
pub struct InProcessLink {
    controller: Controller,
    /// The record of the last published sample.
    record: Option<CycleRecord>,
    /// Its actuation, until the plant side takes it.
    pending: Option<Actuation>,
}

impl InProcessLink {
    /// A link to `controller`.
    pub fn new(controller: Controller) -> Self {
        Self {
            controller,
            record: None,
            pending: None,
        }
    }

    /// The controller.
    pub fn controller(&self) -> &Controller {
        &self.controller
    }

    /// The record of the last cycle whose sample was published.
    pub fn last_record(&self) -> Option<&CycleRecord> {
        self.record.as_ref()
    }
}

impl PlantLink for InProcessLink {
    fn connect(&mut self) -> Result<(), PlantProcessError> {
        Ok(())
    }

    /// Answers sample k at once (module documentation). A sample without a setpoint is
    /// answered for the default one (the scenario always has one).
    fn publish_sample(
        &mut self,
        setpoint: Option<&Setpoint>,
        truth: Option<&PlantTruth>,
        measurement: &Measurement,
    ) -> Result<(), PlantProcessError> {
        let setpoint = setpoint.copied().unwrap_or_default();
        let start = Instant::now();
        let (actuation, state) = self.controller.feedback(measurement, &setpoint);
        let feedback_call_ns = elapsed_ns(start);
        let start = Instant::now();
        self.controller.prepare();
        let prepare_call_ns = elapsed_ns(start);
        self.pending = Some(actuation);
        self.record = Some(CycleRecord {
            measurement: *measurement,
            setpoint,
            actuation,
            state,
            truth: truth.copied().unwrap_or_default(),
            feedback_call_ns,
            prepare_call_ns,
        });
        Ok(())
    }

    /// A simulation has no deadline monitor's stream: the records are the output.
    fn publish_timing(&mut self, _timing: &CycleTiming) -> Result<(), PlantProcessError> {
        Ok(())
    }

    fn publish_truth(&mut self, _truth: &PlantTruth) -> Result<(), PlantProcessError> {
        Ok(())
    }

    /// The answer is there at once; no other is coming.
    fn wait_actuation(
        &mut self,
        seq: u64,
        _deadline_ns: u64,
    ) -> Result<Option<Received>, PlantProcessError> {
        Ok(self
            .pending
            .take()
            .filter(|a| a.seq == seq)
            .map(|actuation| Received {
                actuation,
                t_act_rx_ns: monotonic_now_ns(),
            }))
    }

    fn termination_requested(&self) -> bool {
        false
    }

    /// The controller lives as long as the link: an actuation that is not there will not
    /// come, and the plant side is told at once.
    fn peer_gone(&self) -> bool {
        self.pending.is_none()
    }
}
