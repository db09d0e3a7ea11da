//! The `plant` process: the plant emulator as the run's clock (architecture §1-2), running
//! the one plant-side cycle of [`crate::hil::cycle`] with the [`EmulatorSide`].
//!
//! Cycle k: publish setpoint k, the truth at t_k and measurement k; simulate period k with
//! the actuation chosen at its start; wait for actuation k (realtime: until period k+1 is
//! due, lockstep: until it arrives); at the start of period k+1 the deadline monitor
//! ([`crate::hil::monitor::DeadlineMonitor`]) closes cycle k, publishes its [`CycleTiming`] and says what to
//! apply over period k+1 (eq. 11). The loop allocates nothing and never blocks on a
//! subscriber.
//!
//! - **realtime**: absolute periodic wake-ups at `run.rate_hz` on CLOCK_MONOTONIC
//!   ([`rsm_ipc::PeriodicClock`]); measurements carry the CLOCK_MONOTONIC publication instant. A
//!   wake-up so late that deadlines passed skips them (the simulated plant advances one
//!   period per served deadline) and counts them as overruns. After publishing measurement
//!   k the plant first waits for actuation k (with the plant's wait strategy) until the
//!   pre-step window ends, [`EmulatorSide`]'s reserve before the next deadline, so that an
//!   actuation arriving in time is timestamped on arrival, not after the plant's own step;
//!   then it simulates period k (with actuation k-1: receiving actuation k earlier does
//!   not change what is applied when, eq. 11) and, if actuation k has not come yet, waits
//!   for it until the next deadline. The reserve is twice a decaying peak of the measured
//!   plant step time plus [`STEP_RESERVE_MARGIN_NS`]: the step (about 7 us average VSI,
//!   more with the switching model) then still ends before the deadline, and a host stall
//!   during one step shrinks the window only for the next few dozen periods.
//! - **lockstep**: measurements carry the simulated time, nothing is over budget, and the
//!   plant calls the emulator exactly as [`crate::simulation::Simulation::step`] does, so
//!   the actuation and truth streams are bit-identical to `simulate`.
//!
//! Exactly one controller drives the machine: [`IpcLink::connect`] refuses to start while
//! more than one process publishes actuations on the run (or, with `--controller-pid`, while
//! the one publisher is another process), and the loop reads the actuation publishers'
//! count every cycle (a counter in iceoryx2's shared memory: 6-16 ns, no system call, no
//! allocation); a second publisher puts the plant in the safe state at the cycle it closes
//! next, whatever actuation arrived ([`SafeStateReason::ForeignActuationPublisher`]).

use core::time::Duration;

use rsm_config::RunMode;
use rsm_ipc::names::EventDirection;
use rsm_ipc::progress::{LOCKSTEP_RECORDER_LAG_CYCLES, RecorderProgress};
use rsm_ipc::wait::WaitError;
use rsm_ipc::{
    Actuation, CycleTiming, IpcNode, Measurement, PlantTruth, Publisher, ServiceNames, Setpoint,
    Waiter, Wake, monotonic_now_ns,
};
use rsm_plant::{Plant, PlantError};
use serde::{Deserialize, Serialize};

use crate::hil::cycle::{EmulatorSide, Pacing, run_cycle};
use crate::hil::liveness::{ProcessWatch, WatchError};
use crate::hil::monitor::{Received, SafeStateCause};
use crate::hil::setup::{
    IpcError, ProcessSetup, Role, SetupError, from_ipc_errors, report_warnings,
};
use crate::hil::streams::SamplePorts;
use crate::simulation::cycle_count;

/// How long the plant waits for the controller and the recorder to connect.
pub const CONNECT_TIMEOUT: Duration = Duration::from_secs(30);
/// In lockstep, how long the plant waits for an actuation before it treats the controller
/// as gone.
pub const LOCKSTEP_ANSWER_TIMEOUT: Duration = Duration::from_secs(5);
/// Pause between looks at the recorder's progress while a lockstep plant waits for it.
const RECORDER_HOLD_PAUSE: Duration = Duration::from_micros(200);
/// How long a lockstep plant waits for a recorder that does not catch up before it goes
/// on without waiting (a recorder stopped or killed; what it loses is counted).
const RECORDER_HOLD_TIMEOUT_NS: u64 = 5_000_000_000;
/// Fixed part of the time kept free before a realtime deadline for simulating the period
/// (wake-up latency of the event wait and the publications after the step).
pub const STEP_RESERVE_MARGIN_NS: u64 = 20_000;
/// Simulated time the plant runs in the safe state before it stops: the load machine's
/// torque falls below 1 % of the paper's 58 N*m within 10 ms (rsm-plant
/// `tests/safe_state.rs`).
pub const SAFE_STATE_DURATION_S: f64 = 0.01;

/// Options of the plant process beyond the configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct PlantOptions {
    /// Cycles to run (default: the scenario's duration).
    pub cycles: Option<u64>,
    /// Subscribers of the measurement stream to wait for before the first sample
    /// (controller and recorder: 2).
    pub expect_subscribers: usize,
    /// The controller's pid: when it has exited, the plant goes to the safe state at the
    /// first missing actuation instead of waiting for `max_consecutive_misses`.
    pub controller_pid: Option<i32>,
}

/// What the plant reports at the end of a run (one JSON line on stdout).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct PlantReport {
    /// Cycles run (measurements published).
    pub cycles: u64,
    /// Cycles flagged `DEADLINE_MISSED`.
    pub deadline_misses: u64,
    /// Periods run on the fallback voltage.
    pub fallback_periods: u64,
    /// Realtime deadlines skipped because a wake-up came too late.
    pub overruns: u64,
    /// Whether SIGINT or SIGTERM stopped the run early.
    pub interrupted: bool,
    /// Wall-clock time from the first sample to the end of the loop in s.
    pub loop_s: f64,
    /// The wire's counters and times (a `bridge` only).
    #[serde(default)]
    pub wire: Option<crate::hil::bridge::WireReport>,
    /// Lockstep cycles before which the plant waited for the recorder to catch up.
    #[serde(default)]
    pub recorder_holds: u64,
}

/// Failure of the plant process.
#[derive(Debug, thiserror::Error)]
pub enum PlantProcessError {
    /// The process could not be set up.
    #[error(transparent)]
    Setup(#[from] SetupError),
    /// The emulator could not be built.
    #[error("cannot build the plant emulator: {0}")]
    Plant(#[from] PlantError),
    /// An iceoryx2 operation failed.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// The controller's pid cannot be watched.
    #[error("--controller-pid: {0}")]
    Watch(#[from] WatchError),
    /// The link to the controller side failed (a socket, a frame).
    #[error("{0}")]
    Link(String),
    /// The rate gives a zero period.
    #[error("run.rate_hz gives a period of 0 ns")]
    ZeroPeriod,
    /// The controller or the recorder did not connect in time.
    #[error(
        "the controller and recorder did not connect within {timeout_s} s \
         (actuation publishers {publishers}, measurement subscribers {subscribers} of {expected})"
    )]
    ConnectTimeout {
        /// The timeout in s.
        timeout_s: u64,
        /// Actuation publishers seen.
        publishers: usize,
        /// Measurement subscribers seen.
        subscribers: usize,
        /// Measurement subscribers expected.
        expected: usize,
    },
    /// Another process publishes actuations on the run: the plant does not start.
    #[error(
        "refusing to start: {publishers} Actuation publishers on run `{run_id}` (pids {}){}; \
         exactly one controller may drive the machine: stop the other process or use another \
         run id", pid_list(pids), controller_pid.map_or_else(String::new, |p| format!(", the controller is pid {p}"))
    )]
    ForeignActuationPublisher {
        /// The run id.
        run_id: String,
        /// Actuation publishers on the run.
        publishers: usize,
        /// Their process ids.
        pids: Vec<i32>,
        /// The controller's pid (`--controller-pid`), if known.
        controller_pid: Option<i32>,
    },
    /// The plant went to the safe state and stopped the run.
    #[error(
        "safe state (zero voltage vector, load machine torque off) after cycle {seq}: {cause}; \
         load torque {torque_load_nm:.2} N*m after {periods} periods in the safe state; \
         the run is stopped"
    )]
    SafeState {
        /// The cycle whose missing actuation (or whose foreign publisher) triggered it.
        seq: u64,
        /// Why.
        cause: SafeStateReason,
        /// Periods simulated in the safe state before the stop.
        periods: u64,
        /// The load machine's torque at the stop in N*m.
        torque_load_nm: f64,
    },
}

from_ipc_errors!(PlantProcessError);

/// Why the plant entered the safe state.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SafeStateReason {
    /// The deadline monitor's decision (misses, or the controller gone).
    Monitor(SafeStateCause),
    /// A second `Actuation` publisher appeared on the run (exactly one controller may drive
    /// the machine): how many there were, and their pids.
    ForeignActuationPublisher {
        /// Actuation publishers on the run when it was seen.
        publishers: usize,
        /// Their process ids (as far as they could still be read).
        pids: Vec<i32>,
    },
    /// The plant side itself entered its safe state (a board's watchdog, trip or miss limit),
    /// in its words.
    Board(&'static str),
}

impl core::fmt::Display for SafeStateReason {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            SafeStateReason::Monitor(SafeStateCause::ConsecutiveMisses(n)) => {
                write!(f, "{n} consecutive deadline misses")
            }
            SafeStateReason::Monitor(SafeStateCause::ControllerGone) => {
                f.write_str("the controller is gone (exited or not answering)")
            }
            SafeStateReason::ForeignActuationPublisher { publishers, pids } => write!(
                f,
                "a second Actuation publisher appeared on the run ({publishers} publishers, \
                 pids {}; exactly one controller may drive the machine)",
                pid_list(pids)
            ),
            SafeStateReason::Board(why) => f.write_str(why),
        }
    }
}

/// `12, 34` (or `unknown`).
fn pid_list(pids: &[i32]) -> String {
    if pids.is_empty() {
        return "unknown".to_owned();
    }
    pids.iter()
        .map(i32::to_string)
        .collect::<Vec<_>>()
        .join(", ")
}

/// The plant side's link to the rest of the set: where its samples go and where the
/// actuations come from. The `plant` process links over iceoryx2 ([`IpcLink`]); the
/// `io-endpoint` links over UDP to a `bridge` (`crate::hil::endpoint`). Both run the one
/// plant-side cycle of [`crate::hil::cycle::run_cycle`] (the emulator's through
/// [`run_plant_loop`], the bridge's with the board as its plant side), so a lockstep run over
/// either is bit-identical to `simulate`.
pub trait PlantLink {
    /// Waits until the peers are connected (the controller, and the subscribers the link
    /// expects).
    fn connect(&mut self) -> Result<(), PlantProcessError>;
    /// Publishes sample k: its setpoint (if the run's source has one), the plant's true
    /// state (if the plant side has one: a board has none) and the measurement, in this
    /// order, and wakes the controller side.
    fn publish_sample(
        &mut self,
        setpoint: Option<&Setpoint>,
        truth: Option<&PlantTruth>,
        measurement: &Measurement,
    ) -> Result<(), PlantProcessError>;
    /// Publishes the deadline monitor's record of a closed cycle.
    fn publish_timing(&mut self, timing: &CycleTiming) -> Result<(), PlantProcessError>;
    /// Publishes a true state of the safe state (no measurement goes with it).
    fn publish_truth(&mut self, truth: &PlantTruth) -> Result<(), PlantProcessError>;
    /// Waits for actuation `seq` until `deadline_ns` (CLOCK_MONOTONIC); older actuations
    /// (late answers) are dropped. `None`: none arrived in time, or a stop signal came.
    fn wait_actuation(
        &mut self,
        seq: u64,
        deadline_ns: u64,
    ) -> Result<Option<Received>, PlantProcessError>;
    /// Whether SIGINT or SIGTERM asked the process to stop.
    fn termination_requested(&self) -> bool;
    /// In lockstep, how long the plant side waits for an actuation before it treats the
    /// controller as gone, in ns.
    fn lockstep_answer_timeout_ns(&self) -> u64 {
        LOCKSTEP_ANSWER_TIMEOUT.as_nanos() as u64
    }
    /// Whether the controller side is known to be gone (its process exited, or the link
    /// said goodbye).
    fn peer_gone(&self) -> bool;
    /// Lockstep only, before sample `seq` is published: waits while the recorder holds
    /// fewer than `seq - LOCKSTEP_RECORDER_LAG_CYCLES` cycles (lossless lockstep, see
    /// [`rsm_ipc::progress`]); returns whether it had to wait. A link without a recorder
    /// never waits.
    fn hold_for_recorder(&mut self, _seq: u64) -> bool {
        false
    }
    /// Called once when the plant enters the safe state (the link may tell its peer).
    fn on_safe_state(&mut self, _cause: SafeStateCause) {}
    /// Checked once per cycle, on the real-time path (no allocation, no system call): the
    /// number of actuation publishers on the run when there is more than one (a process
    /// besides the controller publishes actuations). A link without a shared actuation
    /// stream has none.
    fn foreign_actuation_publishers(&self) -> Option<usize> {
        None
    }
    /// The pids of the actuation publishers, for the error once a foreign one was seen
    /// (allocates; off the real-time path).
    fn actuation_publisher_pids(&self) -> Vec<i32> {
        Vec::new()
    }
}

/// The `plant` process's link: iceoryx2 publishers, the actuation waiter and the
/// controller's pid.
pub struct IpcLink {
    node: IpcNode,
    samples: SamplePorts,
    timings: Publisher<CycleTiming>,
    actuations: Waiter<Actuation>,
    watch: Option<ProcessWatch>,
    controller_pid: Option<i32>,
    expect_subscribers: usize,
    with_truth: bool,
    /// Lockstep with a recorder: its progress (lossless lockstep).
    recorder: Option<RecorderProgress>,
}

impl IpcLink {
    /// The ports of the plant role on the services of `setup`'s run id. The plant waits
    /// for actuations with the run's strategy (`run.wait`; sleep-then-spin spins) and wakes
    /// the controller with the matching [`Wake`].
    pub fn new(setup: &ProcessSetup, options: &PlantOptions) -> Result<Self, PlantProcessError> {
        Self::for_node(setup, options, Role::Plant.name(), true)
    }

    /// The same ports for a node named `node_name` (the `bridge`); without `with_truth` no
    /// true state is published and the start-up handshake does not wait for its subscriber
    /// (a board has no truth).
    pub fn for_node(
        setup: &ProcessSetup,
        options: &PlantOptions,
        node_name: &str,
        with_truth: bool,
    ) -> Result<Self, PlantProcessError> {
        let node = IpcNode::new(node_name, ServiceNames::new(setup.run_id.clone()))?;
        let strategy = setup.plant_wait_strategy();
        Ok(Self {
            samples: SamplePorts::new(
                &node,
                Wake::new(&node, EventDirection::PlantToController, strategy)?,
                true,
            )?,
            timings: node.publisher()?,
            actuations: Waiter::<Actuation>::new(&node, strategy)?,
            watch: options.controller_pid.map(ProcessWatch::new).transpose()?,
            controller_pid: options.controller_pid,
            expect_subscribers: options.expect_subscribers,
            with_truth,
            recorder: (setup.config.run.mode == RunMode::Lockstep
                && options.expect_subscribers >= 2)
                .then(|| RecorderProgress::open(node.names()))
                .transpose()?,
            node,
        })
    }
}

impl PlantLink for IpcLink {
    /// Waits until the controller publishes actuations, `expect_subscribers` processes
    /// subscribe to the measurements and, with a recorder (`expect_subscribers >= 2`), the
    /// telemetry streams have a subscriber. Refuses (never starts the loop) while more than
    /// one process publishes actuations on the run, or, with `--controller-pid`, while the
    /// one publisher is another process.
    fn connect(&mut self) -> Result<(), PlantProcessError> {
        let expected = self.expect_subscribers;
        let start = std::time::Instant::now();
        loop {
            let publishers = self.actuations.subscriber().publisher_count();
            if publishers >= 1 {
                let pids = self.actuations.subscriber().publisher_pids();
                let foreign = publishers > 1
                    || self
                        .controller_pid
                        .is_some_and(|c| pids.iter().any(|&p| p != c));
                if foreign {
                    return Err(PlantProcessError::ForeignActuationPublisher {
                        run_id: self.node.names().run_id().to_string(),
                        publishers,
                        pids,
                        controller_pid: self.controller_pid,
                    });
                }
            }
            let subscribers = self.samples.measurement_subscribers();
            let telemetry = expected < 2
                || ((!self.with_truth || self.samples.truth_subscribers() >= 1)
                    && self.timings.subscriber_count() >= 1);
            if publishers >= 1 && subscribers >= expected && telemetry {
                return Ok(());
            }
            if start.elapsed() > CONNECT_TIMEOUT || self.node.termination_requested() {
                return Err(PlantProcessError::ConnectTimeout {
                    timeout_s: CONNECT_TIMEOUT.as_secs(),
                    publishers,
                    subscribers,
                    expected,
                });
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    fn publish_sample(
        &mut self,
        setpoint: Option<&Setpoint>,
        truth: Option<&PlantTruth>,
        measurement: &Measurement,
    ) -> Result<(), PlantProcessError> {
        Ok(self.samples.publish(setpoint, truth, measurement)?)
    }

    fn publish_timing(&mut self, timing: &CycleTiming) -> Result<(), PlantProcessError> {
        self.timings.publish(timing)?;
        Ok(())
    }

    fn publish_truth(&mut self, truth: &PlantTruth) -> Result<(), PlantProcessError> {
        Ok(self.samples.publish_truth(truth)?)
    }

    fn wait_actuation(
        &mut self,
        seq: u64,
        deadline_ns: u64,
    ) -> Result<Option<Received>, PlantProcessError> {
        Ok(wait_until(&self.node, &self.actuations, seq, deadline_ns)?)
    }

    fn termination_requested(&self) -> bool {
        self.node.termination_requested()
    }

    fn hold_for_recorder(&mut self, seq: u64) -> bool {
        let Some(recorder) = &self.recorder else {
            return false;
        };
        if seq
            < recorder
                .cycles()
                .saturating_add(LOCKSTEP_RECORDER_LAG_CYCLES)
        {
            return false;
        }
        let start_ns = monotonic_now_ns();
        loop {
            std::thread::sleep(RECORDER_HOLD_PAUSE);
            if seq
                < recorder
                    .cycles()
                    .saturating_add(LOCKSTEP_RECORDER_LAG_CYCLES)
                || self.node.termination_requested()
            {
                return true;
            }
            if monotonic_now_ns().saturating_sub(start_ns) > RECORDER_HOLD_TIMEOUT_NS {
                eprintln!(
                    "plant: warning: the recorder has not caught up for {} s; lockstep goes on without waiting for it (the samples it loses are counted)",
                    RECORDER_HOLD_TIMEOUT_NS / 1_000_000_000
                );
                self.recorder = None;
                return true;
            }
        }
    }

    fn peer_gone(&self) -> bool {
        self.watch.as_ref().is_some_and(ProcessWatch::has_exited)
    }

    fn foreign_actuation_publishers(&self) -> Option<usize> {
        let publishers = self.actuations.subscriber().publisher_count();
        (publishers > 1).then_some(publishers)
    }

    fn actuation_publisher_pids(&self) -> Vec<i32> {
        self.actuations.subscriber().publisher_pids()
    }
}

/// Runs the plant process of `setup` over iceoryx2; `on_ready` is called once the ports
/// exist.
pub fn run_plant(
    setup: &ProcessSetup,
    options: &PlantOptions,
    on_ready: impl FnOnce(),
) -> Result<PlantReport, PlantProcessError> {
    let plant = Plant::new(
        &setup.config,
        &setup.machine,
        setup.scenario.speed_ref_rad_s,
    )?;
    let mut link = IpcLink::new(setup, options)?;
    let warnings = setup.apply_realtime(Role::Plant)?;
    report_warnings(Role::Plant, &warnings);
    on_ready();
    link.connect()?;
    run_plant_loop(setup, plant, &mut link, options.cycles)
}

/// The plant-side cycle ([`crate::hil::cycle`]) of the emulator `plant` over `link`, for
/// `cycles` cycles (default: the scenario's duration), after the link is connected: paced by
/// its own clock in realtime, by the controller's answers in lockstep.
pub fn run_plant_loop(
    setup: &ProcessSetup,
    plant: Plant,
    link: &mut impl PlantLink,
    cycles: Option<u64>,
) -> Result<PlantReport, PlantProcessError> {
    let period_ns = setup.period_ns();
    if period_ns == 0 {
        return Err(PlantProcessError::ZeroPeriod);
    }
    let cycles = cycles.unwrap_or(cycle_count(&setup.scenario, plant.period_s()) as u64);
    let mut pacing = Pacing::own_clock(setup.config.run.mode, period_ns)?;
    let mut side = EmulatorSide::new(&setup.config, &setup.scenario, plant, &pacing);
    run_cycle(&setup.scenario, &mut side, link, &mut pacing, cycles)
}

/// Waits for actuation `seq` until `deadline_ns`; older actuations (late answers) are
/// dropped.
fn wait_until(
    node: &IpcNode,
    actuations: &Waiter<Actuation>,
    seq: u64,
    deadline_ns: u64,
) -> Result<Option<Received>, IpcError> {
    loop {
        let waited = match actuations.wait(monotonic_now_ns(), deadline_ns) {
            // A blocking event wait is interrupted by SIGINT/SIGTERM: the loop stops.
            Err(WaitError::Listen(_)) if node.termination_requested() => return Ok(None),
            waited => waited?,
        };
        match waited {
            Some(latest) if latest.sample.seq == seq => {
                return Ok(Some(Received {
                    actuation: latest.sample,
                    t_act_rx_ns: monotonic_now_ns(),
                }));
            }
            Some(_) => {}
            None => return Ok(None),
        }
    }
}
