//! The plant-side cycle: one loop for every plant side of the process set (issue 11 §1).
//!
//! A run's plant side is where the samples come from and where the actuations go: the
//! emulator ([`EmulatorSide`], in the `plant` process and the `io-endpoint`) or an I/O board
//! behind the wire (`crate::hil::bridge`). Its link to the controller side is a
//! [`PlantLink`] (iceoryx2, or UDP for the `io-endpoint`), its clock a [`Pacing`]. The one
//! loop [`run_cycle`] holds everything they share, so each fact of a cycle exists once:
//!
//! 1. **start of cycle k** ([`Pacing`]): a periodic wake-up (the emulator is the clock), the
//!    close of the previous cycle (lockstep), or the board's MEAS k (the board is the clock);
//!    the side gives sample k ([`PlantSide::begin`]);
//! 2. **close of cycle k-1** ([`PlantSide::close`]): its [`CycleTiming`] and what happens
//!    next; a second `Actuation` publisher on the run is a safe-state cause whatever the
//!    side decided; the timing is published, and a safe state ends the run
//!    ([`PlantSide::enter_safe_state`]);
//! 3. **sample k**: the scenario's setpoint k ([`setpoint_at`]: the setpoints come from the
//!    scenario beside the plant side, not from it), the true state if the side has one (a
//!    board has none), the measurement;
//! 4. **actuation k**: waited for as the pacing says (realtime: until the answer window ends,
//!    [`PlantSide::answer_reserve_ns`] before the end of the period; lockstep: until it
//!    arrives or the controller is gone); the side simulates period k
//!    ([`PlantSide::advance`]: the emulator with actuation k-1, eq. 11; a board runs on its
//!    own) and takes actuation k for period k+1 ([`PlantSide::commit`]: the emulator keeps it,
//!    the bridge sends it as ACT k). A second `Actuation` publisher seen before the commit
//!    (or during a lockstep wait, whose one-sample buffer its samples could fill) hands
//!    nothing on: cycle k closes at once in the safe state.
//!
//! The loop allocates nothing and never blocks on a subscriber; a lockstep run is
//! bit-identical to `simulate` because the emulator side calls the same
//! [`Emulator`](crate::simulation::Emulator) in the same order as
//! [`Simulation::step`](crate::simulation::Simulation::step).

use rsm_config::{Config, RunConfig, RunMode, Scenario};
use rsm_ipc::{
    CycleTiming, Measurement, PeriodicClock, PlantTruth, Setpoint, cycle_flags, monotonic_now_ns,
};
use rsm_plant::Plant;

use crate::hil::monitor::{Apply, DeadlineMonitor, Received, SafeStateCause};
use crate::hil::plant::{
    PlantLink, PlantProcessError, PlantReport, SAFE_STATE_DURATION_S, STEP_RESERVE_MARGIN_NS,
    SafeStateReason,
};
use crate::simulation::{Emulator, setpoint_at};

/// Slice of a blocking lockstep wait between liveness and signal checks.
const LOCKSTEP_SLICE_NS: u64 = 1_000_000;

/// How cycle k of the plant side starts and how long its actuation is waited for.
#[derive(Debug)]
pub enum Pacing {
    /// Realtime, the plant side is the clock: absolute periodic wake-ups on CLOCK_MONOTONIC;
    /// actuation k is waited for until the answer window before the next wake-up ends, then
    /// (if it has not come) until the wake-up itself.
    Periodic(PeriodicClock),
    /// No clock: cycle k+1 starts once actuation k has arrived (or the controller is gone,
    /// or did not answer within [`LOCKSTEP_ANSWER_TIMEOUT`]).
    Lockstep,
    /// Realtime, the plant side's frames are the clock (a board): cycle k starts when
    /// sample k arrives, and actuation k is waited for until `period_ns` after that, less
    /// the side's [`PlantSide::answer_reserve_ns`].
    External {
        /// The control period in ns.
        period_ns: u64,
    },
}

impl Pacing {
    /// The pacing of a plant side that is its own clock (the emulator): periodic at
    /// `period_ns` in realtime, lockstep otherwise.
    pub fn own_clock(mode: RunMode, period_ns: u64) -> Result<Self, PlantProcessError> {
        Ok(match mode {
            RunMode::Realtime => Self::Periodic(
                PeriodicClock::new(period_ns).map_err(|_| PlantProcessError::ZeroPeriod)?,
            ),
            RunMode::Lockstep => Self::Lockstep,
        })
    }

    /// The pacing of a plant side whose frames are the clock (a board): its frames in
    /// realtime, lockstep otherwise.
    pub fn external(mode: RunMode, period_ns: u64) -> Self {
        match mode {
            RunMode::Realtime => Self::External { period_ns },
            RunMode::Lockstep => Self::Lockstep,
        }
    }

    /// Whether cycles follow the controller's answers (no deadlines, simulated time).
    pub fn is_lockstep(&self) -> bool {
        matches!(self, Self::Lockstep)
    }

    /// The periodic clock, if the plant side is its own clock in realtime.
    pub fn clock_mut(&mut self) -> Option<&mut PeriodicClock> {
        match self {
            Self::Periodic(clock) => Some(clock),
            _ => None,
        }
    }

    /// The deadline monitor's turnaround budget in ns for a run of `run`: none (`u64::MAX`)
    /// in lockstep, where nothing is over budget.
    pub fn budget_ns(&self, run: &RunConfig) -> u64 {
        if self.is_lockstep() {
            u64::MAX
        } else {
            (run.deadline_budget_s * 1e9).round() as u64
        }
    }
}

/// Where the setpoints of a run come from, beside the plant side (issue 11 §1: not from
/// inside the emulator; the bridge and republish need them too). Allocation-free.
pub trait SetpointSource {
    /// The setpoint of sample `seq` (period `period_s`), if there is one.
    fn setpoint(&self, seq: u64, period_s: f64) -> Option<Setpoint>;
}

/// A scenario's setpoints ([`setpoint_at`]): there is one for every sample.
impl SetpointSource for Scenario {
    fn setpoint(&self, seq: u64, period_s: f64) -> Option<Setpoint> {
        Some(setpoint_at(self, seq, period_s))
    }
}

/// Sample k as the plant side gives it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Its period index k (a board's may skip periods whose MEAS was lost).
    pub seq: u64,
    /// The measurement (its `t_sample_ns` is replaced by the publication instant in
    /// realtime).
    pub measurement: Measurement,
    /// The true state at the sampling instant, if the side has one (a board has none).
    pub truth: Option<PlantTruth>,
    /// When the sample arrived (CLOCK_MONOTONIC), for a side whose samples arrive (a board);
    /// `None`: the loop takes the publication instant.
    pub arrived_ns: Option<u64>,
}

/// How the start of a cycle went.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Begin {
    /// Sample k is there.
    Sample(Sample),
    /// The plant side ended the session (a board that runs a fixed number of periods).
    End,
    /// A stop signal came while waiting for the sample.
    Interrupted,
}

/// What happens after a closed cycle.
#[derive(Debug, Clone, PartialEq)]
pub enum Verdict {
    /// The run goes on.
    Go,
    /// The safe state (zero voltage vector, load machine torque off), and the run stops.
    SafeState(SafeStateReason),
}

/// A plant side: where samples come from and where actuations go (see the module
/// documentation). Every method but [`PlantSide::enter_safe_state`] is on the real-time path:
/// no allocation, no lock, no blocking call besides the link, the socket and the clock.
pub trait PlantSide {
    /// The side's failure (it carries the plant side's own, e.g. the board's silence).
    type Error: From<PlantProcessError>;

    /// The control period T_s in s.
    fn period_s(&self) -> f64;

    /// Starts cycle `k` (the index after the last sample; a board's MEAS says its own) and
    /// gives its sample; an emulator has it at once, a board's arrives (waited for as long
    /// as the side allows, watching `link`).
    fn begin<L: PlantLink>(&mut self, k: u64, link: &mut L) -> Result<Begin, Self::Error>;

    /// Closes cycle `seq` now that the next one has begun: its timing record and what
    /// happens next. `controller_gone`: no actuation came and the controller is known to be
    /// gone.
    fn close(&mut self, seq: u64, controller_gone: bool) -> (CycleTiming, Verdict);

    /// Time kept free before the end of the period after the first wait for the actuation
    /// (realtime), for what the side still does in the period: the emulator simulates it, the
    /// bridge sends the ACT in time for the board's update instant.
    fn answer_reserve_ns(&self) -> u64;

    /// Runs period `k` on the plant side (the emulator simulates it with actuation k-1, eq.
    /// 11; a board runs it on its own): `setpoint` is the period's setpoint, if any (its
    /// speed reference drives the load machine).
    fn advance(&mut self, setpoint: Option<&Setpoint>);

    /// Hands actuation `seq` (`None`: none in time) for period `seq + 1` to the plant side;
    /// `t_sample_ns` is when sample `seq` was published (or arrived), `setpoint` its setpoint.
    fn commit<L: PlantLink>(
        &mut self,
        seq: u64,
        t_sample_ns: u64,
        setpoint: Option<&Setpoint>,
        received: Option<Received>,
        link: &mut L,
    ) -> Result<(), Self::Error>;

    /// Enters the safe state after cycle `seq` for `reason` and returns the error that stops
    /// the run (off the real-time path: it may allocate).
    fn enter_safe_state<L: PlantLink>(
        &mut self,
        seq: u64,
        reason: SafeStateReason,
        link: &mut L,
        pacing: &mut Pacing,
    ) -> Self::Error;

    /// Fills the side's counters into the report at the end of the run.
    fn finish(&mut self, report: &mut PlantReport, pacing: &Pacing);
}

/// Runs the plant-side cycle (see the module documentation) of `side` over `link`, paced by
/// `pacing`, with the setpoints of `setpoints`, for `cycles` cycles (or until the side ends
/// the session), after the link is connected.
pub fn run_cycle<S: PlantSide, L: PlantLink>(
    setpoints: &impl SetpointSource,
    side: &mut S,
    link: &mut L,
    pacing: &mut Pacing,
    cycles: u64,
) -> Result<PlantReport, S::Error> {
    let mut cycle_loop = CycleLoop::new(cycles);
    while let Step::Cycle(_) = cycle_loop.step(setpoints, side, link, pacing)? {}
    Ok(cycle_loop.finish(side, pacing))
}

/// What one [`CycleLoop::step`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Step {
    /// Cycle k ran: sample k published, actuation k (or its absence) committed.
    Cycle(u64),
    /// The run is over: the cycles are done, the side ended the session, or a stop signal
    /// came ([`PlantReport::interrupted`]).
    Finished,
}

/// The plant-side cycle as a stepper: [`run_cycle`] steps it to the end; `simulate` steps it
/// one cycle per [`Simulation::step`](crate::simulation::Simulation::step). Between two
/// steps it holds the cycle waiting to be closed (closed at the start of the next step, when
/// its successor has begun). Allocation-free.
#[derive(Debug, Clone)]
pub struct CycleLoop {
    cycles: u64,
    report: PlantReport,
    loop_start_ns: Option<u64>,
    /// The cycle waiting to be closed: its seq, whether its actuation came, whether the
    /// controller was found gone while waiting for it.
    open: Option<(u64, bool, bool)>,
    next_k: u64,
    finished: bool,
}

impl CycleLoop {
    /// A loop of `cycles` cycles (`u64::MAX`: until the side ends the session).
    pub fn new(cycles: u64) -> Self {
        Self {
            cycles,
            report: PlantReport::default(),
            loop_start_ns: None,
            open: None,
            next_k: 0,
            finished: false,
        }
    }

    /// Runs one cycle: start of cycle k, close of cycle k-1, sample k, actuation k (module
    /// documentation).
    pub fn step<S: PlantSide, L: PlantLink>(
        &mut self,
        setpoints: &impl SetpointSource,
        side: &mut S,
        link: &mut L,
        pacing: &mut Pacing,
    ) -> Result<Step, S::Error> {
        if self.finished {
            return Ok(Step::Finished);
        }
        let step = self.cycle(setpoints, side, link, pacing);
        if !matches!(step, Ok(Step::Cycle(_))) {
            self.finished = true;
        }
        step
    }

    fn cycle<S: PlantSide, L: PlantLink>(
        &mut self,
        setpoints: &impl SetpointSource,
        side: &mut S,
        link: &mut L,
        pacing: &mut Pacing,
    ) -> Result<Step, S::Error> {
        self.loop_start_ns.get_or_insert_with(monotonic_now_ns);
        let period_s = side.period_s();
        if let Some(clock) = pacing.clock_mut() {
            clock.wait();
        }
        let sample = match side.begin(self.next_k, link)? {
            Begin::Sample(sample) => sample,
            Begin::End => return Ok(Step::Finished),
            Begin::Interrupted => {
                self.report.interrupted = true;
                return Ok(Step::Finished);
            }
        };
        if let Some((seq, answered, gone)) = self.open.take() {
            // A controller that died without answering: known at once (not only after
            // `max_consecutive_misses` periods).
            let gone = gone || (!answered && link.peer_gone());
            let (mut timing, mut verdict) = side.close(seq, gone);
            // Exactly one controller drives the machine: a second actuation publisher is a
            // safe-state cause of its own (whatever actuation arrived is not applied).
            if let Some(reason) = foreign_publisher(link) {
                timing.flags |= cycle_flags::SAFE_STATE;
                verdict = Verdict::SafeState(reason);
            }
            link.publish_timing(&timing)?;
            if let Verdict::SafeState(reason) = verdict {
                return Err(side.enter_safe_state(seq, reason, link, pacing));
            }
        }
        let k = sample.seq;
        if k >= self.cycles {
            return Ok(Step::Finished);
        }
        if link.termination_requested() {
            self.report.interrupted = true;
            return Ok(Step::Finished);
        }
        if pacing.is_lockstep() && link.hold_for_recorder(k) {
            self.report.recorder_holds += 1;
        }
        let setpoint = setpoints.setpoint(k, period_s);
        let t_sample_ns = sample.arrived_ns.unwrap_or_else(monotonic_now_ns);
        let mut measurement = sample.measurement;
        if !pacing.is_lockstep() {
            // The controller and the deadline monitor work on the host's clock; in lockstep
            // the measurement carries the simulated time.
            measurement.t_sample_ns = t_sample_ns;
        }
        link.publish_sample(setpoint.as_ref(), sample.truth.as_ref(), &measurement)?;
        self.report.cycles = self.report.cycles.max(k + 1);
        let mut gone = false;
        let received = match pacing {
            Pacing::Periodic(clock) => {
                let end_ns = clock.next_deadline_ns();
                // Actuation k first, so that one arriving in time is timestamped on arrival,
                // not after the plant side's own work; then the period, then the rest.
                let mut received =
                    link.wait_actuation(k, end_ns.saturating_sub(side.answer_reserve_ns()))?;
                side.advance(setpoint.as_ref());
                if received.is_none() {
                    received = link.wait_actuation(k, end_ns)?;
                }
                received
            }
            Pacing::External { period_ns } => {
                let end_ns = t_sample_ns.saturating_add(*period_ns);
                let received =
                    link.wait_actuation(k, end_ns.saturating_sub(side.answer_reserve_ns()))?;
                side.advance(setpoint.as_ref());
                received
            }
            Pacing::Lockstep => {
                // The plant side's period overlaps the controller's computation.
                side.advance(setpoint.as_ref());
                match wait_lockstep(link, k)? {
                    LockstepWait::Received(r) => Some(r),
                    LockstepWait::Gone => {
                        gone = true;
                        None
                    }
                    LockstepWait::Foreign => None,
                    LockstepWait::Interrupted => {
                        self.report.interrupted = true;
                        return Ok(Step::Finished);
                    }
                }
            }
        };
        // Exactly one controller drives the machine: while a second actuation publisher is
        // on the run, no actuation is handed on (whichever publisher sent it), and cycle k
        // closes at once in the safe state (a board would otherwise get ACT k before the
        // check of the next close; a lockstep wait would otherwise not end).
        if let Some(reason) = foreign_publisher(link) {
            side.commit(k, t_sample_ns, setpoint.as_ref(), None, link)?;
            let (mut timing, _) = side.close(k, false);
            timing.flags |= cycle_flags::SAFE_STATE;
            link.publish_timing(&timing)?;
            return Err(side.enter_safe_state(k, reason, link, pacing));
        }
        let answered = received.is_some();
        side.commit(k, t_sample_ns, setpoint.as_ref(), received, link)?;
        self.open = Some((k, answered, gone));
        self.next_k = k + 1;
        Ok(Step::Cycle(k))
    }

    /// The run's report: the loop's counts and the side's counters.
    pub fn finish<S: PlantSide>(&mut self, side: &mut S, pacing: &Pacing) -> PlantReport {
        side.finish(&mut self.report, pacing);
        self.report.loop_s = self.loop_start_ns.map_or(0.0, |start_ns| {
            monotonic_now_ns().saturating_sub(start_ns) as f64 * 1e-9
        });
        self.report
    }
}

/// The safe-state cause when more than one process publishes actuations on the run (the
/// count is a counter in shared memory; the pids are read only then).
fn foreign_publisher(link: &impl PlantLink) -> Option<SafeStateReason> {
    link.foreign_actuation_publishers().map(|publishers| {
        SafeStateReason::ForeignActuationPublisher {
            publishers,
            pids: link.actuation_publisher_pids(),
        }
    })
}

/// Outcome of a lockstep wait.
enum LockstepWait {
    Received(Received),
    Gone,
    /// A second actuation publisher is on the run (its samples may also take the place of
    /// the controller's in a one-sample buffer).
    Foreign,
    Interrupted,
}

/// Waits for actuation `seq` as long as the controller lives and answers within the link's
/// [`PlantLink::lockstep_answer_timeout_ns`].
fn wait_lockstep(link: &mut impl PlantLink, seq: u64) -> Result<LockstepWait, PlantProcessError> {
    let start_ns = monotonic_now_ns();
    let timeout_ns = link.lockstep_answer_timeout_ns();
    let mut slice_end = start_ns.saturating_add(LOCKSTEP_SLICE_NS);
    loop {
        if let Some(r) = link.wait_actuation(seq, slice_end)? {
            return Ok(LockstepWait::Received(r));
        }
        if link.foreign_actuation_publishers().is_some() {
            return Ok(LockstepWait::Foreign);
        }
        let now_ns = monotonic_now_ns();
        // A dead controller first: a stop signal may follow its death.
        if link.peer_gone() || now_ns.saturating_sub(start_ns) > timeout_ns {
            return Ok(LockstepWait::Gone);
        }
        slice_end = now_ns.saturating_add(LOCKSTEP_SLICE_NS);
        if link.termination_requested() {
            return Ok(LockstepWait::Interrupted);
        }
    }
}

/// The emulator as the plant side of the process set: the [`Emulator`] (the same one
/// `simulate` steps) and the deadline monitor, which decides what is applied over the next
/// period (eq. 11; the miss policy; the safe state).
#[derive(Debug, Clone)]
pub struct EmulatorSide {
    emulator: Emulator,
    monitor: DeadlineMonitor,
    /// Actuation k, when it came, for closing cycle k.
    received: Option<Received>,
    /// When sample k was published, for closing cycle k.
    t_sample_ns: u64,
    /// Decaying peak of the measured period simulation time (realtime answer window).
    step_peak_ns: u64,
    /// Whether the step is timed (realtime only: lockstep has no answer window).
    time_steps: bool,
    /// The speed reference of the scenario (the safe state's periods).
    speed_ref_rad_s: f64,
}

impl EmulatorSide {
    /// The emulator side of `plant` (at its start) for a run of `config` and `scenario`,
    /// paced by `pacing`.
    pub fn new(config: &Config, scenario: &Scenario, plant: Plant, pacing: &Pacing) -> Self {
        let run = &config.run;
        Self {
            emulator: Emulator::new(plant),
            monitor: DeadlineMonitor::new(
                pacing.budget_ns(run),
                run.miss_policy,
                run.max_consecutive_misses,
            ),
            received: None,
            t_sample_ns: 0,
            step_peak_ns: 0,
            time_steps: !pacing.is_lockstep(),
            speed_ref_rad_s: scenario.speed_ref_rad_s,
        }
    }

    /// The emulator (sample k taken, period k not yet simulated).
    pub fn emulator(&self) -> &Emulator {
        &self.emulator
    }
}

impl PlantSide for EmulatorSide {
    type Error = PlantProcessError;

    fn period_s(&self) -> f64 {
        self.emulator.plant().period_s()
    }

    fn begin<L: PlantLink>(&mut self, _k: u64, _link: &mut L) -> Result<Begin, Self::Error> {
        let measurement = *self.emulator.measurement();
        Ok(Begin::Sample(Sample {
            seq: measurement.seq,
            measurement,
            truth: Some(*self.emulator.truth()),
            arrived_ns: None,
        }))
    }

    fn close(&mut self, seq: u64, controller_gone: bool) -> (CycleTiming, Verdict) {
        let (timing, apply) =
            self.monitor
                .close_cycle(seq, self.t_sample_ns, self.received.take(), controller_gone);
        let verdict = match apply {
            Apply::Fresh(a) => {
                self.emulator.apply(a);
                Verdict::Go
            }
            Apply::Hold => Verdict::Go,
            Apply::Zero => {
                self.emulator.apply_zero();
                Verdict::Go
            }
            Apply::SafeState => Verdict::SafeState(SafeStateReason::Monitor(
                self.monitor
                    .safe_state()
                    .unwrap_or(SafeStateCause::ControllerGone),
            )),
        };
        (timing, verdict)
    }

    /// Twice the decayed peak of the period simulation time plus
    /// [`STEP_RESERVE_MARGIN_NS`]: the step (about 7 us average VSI, more with the switching
    /// model) then still ends before the deadline, and a host stall during one step shrinks
    /// the window only for the next few dozen periods.
    fn answer_reserve_ns(&self) -> u64 {
        self.step_peak_ns
            .saturating_mul(2)
            .saturating_add(STEP_RESERVE_MARGIN_NS)
    }

    fn advance(&mut self, setpoint: Option<&Setpoint>) {
        let speed_ref_rad_s = setpoint.map_or(self.speed_ref_rad_s, |s| s.speed_ref_rad_s);
        if !self.time_steps {
            self.emulator.advance(speed_ref_rad_s);
            return;
        }
        let start_ns = monotonic_now_ns();
        self.emulator.advance(speed_ref_rad_s);
        let step_ns = monotonic_now_ns().saturating_sub(start_ns);
        // A peak that follows a longer step at once and otherwise decays by 1/64 per period
        // (a host stall during one step is forgotten within a few hundred periods).
        self.step_peak_ns = step_ns.max(self.step_peak_ns - self.step_peak_ns / 64);
    }

    fn commit<L: PlantLink>(
        &mut self,
        _seq: u64,
        t_sample_ns: u64,
        _setpoint: Option<&Setpoint>,
        received: Option<Received>,
        _link: &mut L,
    ) -> Result<(), Self::Error> {
        self.t_sample_ns = t_sample_ns;
        self.received = received;
        Ok(())
    }

    /// The load machine's torque off and the zero voltage vector on the RSM for
    /// [`SAFE_STATE_DURATION_S`] (at least one period; realtime: paced by the clock),
    /// publishing the truth at its start and after every period so the recording shows the
    /// torque falling.
    fn enter_safe_state<L: PlantLink>(
        &mut self,
        seq: u64,
        reason: SafeStateReason,
        link: &mut L,
        pacing: &mut Pacing,
    ) -> Self::Error {
        if let SafeStateReason::Monitor(cause) = reason {
            link.on_safe_state(cause);
        }
        self.emulator.enter_safe_state();
        let periods = ((SAFE_STATE_DURATION_S / self.period_s()).ceil() as u64).max(1);
        let result = (|| {
            link.publish_truth(self.emulator.truth())?;
            for _ in 0..periods {
                self.emulator.advance(self.speed_ref_rad_s);
                link.publish_truth(self.emulator.truth())?;
                if let Some(clock) = pacing.clock_mut() {
                    clock.wait();
                }
            }
            Ok::<_, PlantProcessError>(())
        })();
        match result {
            Ok(()) => PlantProcessError::SafeState {
                seq,
                cause: reason,
                periods,
                torque_load_nm: self.emulator.truth().torque_load_nm,
            },
            Err(e) => e,
        }
    }

    fn finish(&mut self, report: &mut PlantReport, pacing: &Pacing) {
        report.deadline_misses = self.monitor.deadline_misses();
        report.fallback_periods = self.monitor.fallback_periods();
        report.overruns = match pacing {
            Pacing::Periodic(clock) => clock.overruns(),
            _ => 0,
        };
    }
}
