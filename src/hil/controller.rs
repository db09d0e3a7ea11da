//! The `controller` process: waits for measurement k by the configured strategy
//! (`run.wait`), runs the controller's feedback, sends actuation k at once
//! (stamped with `t_ctrl_rx`/`t_ctrl_tx`), then runs the preparation of the next sample and
//! publishes the [`ControllerState`]. It uses the newest setpoint, which the plant publishes
//! right before each measurement. It stops on SIGINT/SIGTERM, and when the plant is gone
//! (no plant publishes measurements any more, after removing the resources of dead
//! processes). The loop allocates nothing.

use core::time::Duration;

use rsm_controller::{Controller, ControllerError, CurrentController, build_controller};
use rsm_ipc::names::EventDirection;
use rsm_ipc::wait::WaitError;
use rsm_ipc::{
    Actuation, ControllerState, IpcNode, Measurement, Publisher, ServiceNames, Setpoint,
    Subscriber, SubscriberRole, Waiter, Wake, monotonic_now_ns,
};

use serde::{Deserialize, Serialize};

use crate::hil::setup::{
    IpcError, ProcessSetup, Role, SetupError, from_ipc_errors, report_warnings,
};

/// Slice of a wait between signal and plant-liveness checks, in ns.
const WAIT_SLICE_NS: u64 = 10_000_000;
/// Silence of the plant after which the controller removes dead processes' resources and
/// checks whether a plant is still connected.
const PLANT_SILENCE: Duration = Duration::from_millis(100);

/// Why the controller stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ControllerStop {
    /// SIGINT or SIGTERM.
    Signal,
    /// The plant is gone.
    PlantGone,
}

/// What the controller reports at the end (one JSON line on stdout).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ControllerReport {
    /// Measurements answered.
    pub cycles: u64,
    /// Measurements that were replaced by a newer one before the controller read them: the
    /// gaps in the sequence numbers it read (its subscriber holds the newest sample only, so
    /// a replaced one is never seen; a stalled controller skips every measurement of the
    /// stall but the last).
    pub skipped_measurements: u64,
    /// Why it stopped.
    pub stop: ControllerStop,
}

/// Failure of the controller process.
#[derive(Debug, thiserror::Error)]
pub enum ControllerProcessError {
    /// The process could not be set up.
    #[error(transparent)]
    Setup(#[from] SetupError),
    /// The controller could not be built.
    #[error("cannot build the controller: {0}")]
    Controller(#[from] ControllerError),
    /// An iceoryx2 operation failed.
    #[error(transparent)]
    Ipc(#[from] IpcError),
}

from_ipc_errors!(ControllerProcessError);

struct Ports {
    measurements: Waiter<Measurement>,
    setpoints: Subscriber<Setpoint>,
    actuations: Publisher<Actuation>,
    states: Publisher<ControllerState>,
    wake: Wake,
}

/// Runs the controller process of `setup`; `on_ready` is called once the ports exist.
pub fn run_controller(
    setup: &ProcessSetup,
    on_ready: impl FnOnce(),
) -> Result<ControllerReport, ControllerProcessError> {
    let mut controller = build_controller(&setup.config, &setup.machine)?;
    let node = IpcNode::new(
        Role::Controller.name(),
        ServiceNames::new(setup.run_id.clone()),
    )?;
    let strategy = setup.wait_strategy();
    let ports = Ports {
        measurements: Waiter::new(&node, strategy)?,
        setpoints: node.subscriber(SubscriberRole::RealTime)?,
        actuations: node.publisher()?,
        states: node.publisher()?,
        wake: Wake::new(
            &node,
            EventDirection::ControllerToPlant,
            setup.plant_wait_strategy(),
        )?,
    };
    let warnings = setup.apply_realtime(Role::Controller)?;
    report_warnings(Role::Controller, &warnings);
    on_ready();
    Ok(control_loop(
        &node,
        &ports,
        &mut controller,
        setup.period_ns(),
    )?)
}

fn control_loop(
    node: &IpcNode,
    ports: &Ports,
    controller: &mut Controller,
    period_ns: u64,
) -> Result<ControllerReport, IpcError> {
    let mut report = ControllerReport {
        cycles: 0,
        skipped_measurements: 0,
        stop: ControllerStop::Signal,
    };
    let mut setpoint = Setpoint::default();
    let mut expected_ns = monotonic_now_ns();
    let mut last_rx_ns: Option<u64> = None;
    // The sequence number the next measurement has when none is skipped.
    let mut next_seq = 0_u64;
    loop {
        let timeout_ns = monotonic_now_ns().saturating_add(WAIT_SLICE_NS);
        let waited = match ports.measurements.wait(expected_ns, timeout_ns) {
            // A blocking event wait is interrupted by SIGINT/SIGTERM: a stop, no error.
            Err(WaitError::Listen(_)) if node.termination_requested() => return Ok(report),
            waited => waited?,
        };
        let Some(latest) = waited else {
            if node.termination_requested() {
                return Ok(report);
            }
            if plant_gone(node, ports, last_rx_ns) {
                report.stop = ControllerStop::PlantGone;
                return Ok(report);
            }
            continue;
        };
        let t_ctrl_rx_ns = monotonic_now_ns();
        let measurement = latest.sample;
        report.skipped_measurements += measurement.seq.saturating_sub(next_seq);
        next_seq = measurement.seq.saturating_add(1);
        if let Some(s) = ports.setpoints.receive_latest()? {
            setpoint = s.sample;
        }
        let (mut actuation, state) = controller.feedback(&measurement, &setpoint);
        actuation.t_ctrl_rx_ns = t_ctrl_rx_ns;
        actuation.t_ctrl_tx_ns = monotonic_now_ns();
        ports.actuations.publish(&actuation)?;
        ports.wake.wake()?;
        controller.prepare();
        ports.states.publish(&state)?;
        report.cycles += 1;
        last_rx_ns = Some(t_ctrl_rx_ns);
        // The next sample is due one period after this one (realtime measurements carry
        // their CLOCK_MONOTONIC instant; sleep-then-spin sleeps until shortly before).
        expected_ns = measurement.t_sample_ns.saturating_add(period_ns);
        if node.termination_requested() {
            return Ok(report);
        }
    }
}

/// Whether the plant is gone: after [`PLANT_SILENCE`] without a measurement, the resources
/// of dead processes are removed and no measurement publisher is left. Not on the
/// real-time path (only after a silence).
fn plant_gone(node: &IpcNode, ports: &Ports, last_rx_ns: Option<u64>) -> bool {
    let Some(last) = last_rx_ns else {
        return false;
    };
    if monotonic_now_ns().saturating_sub(last) < PLANT_SILENCE.as_nanos() as u64 {
        return false;
    }
    if ports.measurements.subscriber().publisher_count() > 0 {
        node.cleanup_dead_nodes();
    }
    ports.measurements.subscriber().publisher_count() == 0
}
