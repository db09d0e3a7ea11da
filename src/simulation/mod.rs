//! The closed loop in one process: the plant emulator ([`rsm_plant::Plant`]) and a current
//! controller ([`rsm_controller::Controller`]) in lockstep, driven by a scenario.
//!
//! # One cycle (eq. 11: one period of actuation delay)
//!
//! Cycle `k` starts at the sampling instant `t_k = k T_s` (the plant's period boundary):
//!
//! 1. the plant's measurement `m_k` and the scenario's setpoint `s_k` ([`setpoint_at`]:
//!    `torque_ref_at(t_k)`, the constant speed reference) go to the controller's
//!    [`feedback`](rsm_controller::CurrentController::feedback), which returns the
//!    actuation `a_k` and its telemetry;
//! 2. the controller's [`prepare`](rsm_controller::CurrentController::prepare) runs (RTI
//!    preparation of sample `k+1`; after the actuation is "sent", as on the bench);
//! 3. the plant simulates period `k`, `[t_k, t_{k+1})`, with `a_{k-1}` (for `k = 0` the zero
//!    vector, equal duties): `a_k` is applied over period `k+1`, the authors' timing
//!    (authors-simulation §3.1). The plant returns `m_{k+1}` and its true state at `t_{k+1}`.
//!
//! Timing simplification: the authors' controller is first called at `t = 0.24 ms` (one
//! internal step before the first PWM period ends) and their voltage reaches the inverter
//! 10 us after the period boundary; here every instant is a period boundary `k T_s`
//! (the difference is below 4 % of a period and the scenario's segments start at nominal
//! `k * 0.25 s`, as `config/scenarios/*.toml` document).
//!
//! # Determinism
//!
//! Everything in a [`CycleRecord`] except its timing fields is a deterministic function of
//! the configuration, the machine data and the scenario: [`CycleRecord::bits`] lists those
//! numbers' bits, so a HIL run in lockstep mode can prove it computed the same bits as
//! `simulate`.
//!
//! Modules: [`metrics`] (current tracking, voltage limits, compute time, per-step figures),
//! [`csv`] (every cycle as CSV).

pub mod csv;
pub mod emulator;
pub mod in_process;
pub mod metrics;

use rsm_config::{Config, ConfigError, ControllerKind, Scenario, VsiModel};
use rsm_controller::{Controller, ControllerError, build_controller};
use rsm_inverter::{disk_radius_v, is_in_safety_hexagon_dq};
use rsm_ipc::{Actuation, ControllerState, Measurement, PlantTruth, Setpoint, actuation_status};
use rsm_machine::fem::MachineData;
use rsm_plant::{Plant, PlantError};

use crate::hil::cycle::{CycleLoop, EmulatorSide, Pacing, Step};
use crate::hil::plant::PlantProcessError;

pub use emulator::{Emulator, zero_actuation};
pub use in_process::InProcessLink;
pub use metrics::{ComputeSummary, MetricsSettings, RunMetrics, StepMetrics, evaluate};

/// Longest run [`Simulation::new`] accepts, in cycles (500 s at 4 kHz; the records of
/// such a run take about 1 GB).
pub const MAX_CYCLES: u64 = 2_000_000;

/// Number of 64-bit words of [`CycleRecord::bits`].
pub const RECORD_WORDS: usize = 51;

/// Building a simulation failed.
#[derive(Debug, thiserror::Error)]
pub enum SimulationError {
    /// The plant could not be built from the configuration and the machine data.
    #[error("cannot build the plant")]
    Plant(#[from] PlantError),
    /// The controller could not be built from the configuration and the machine data.
    #[error("cannot build the controller")]
    Controller(#[from] ControllerError),
    /// The configuration (changed in code) is invalid.
    #[error("invalid configuration")]
    Config(#[from] ConfigError),
    /// The scenario is longer than [`MAX_CYCLES`] control periods.
    #[error(
        "scenario {scenario}: {duration_s} s is {cycles} control periods, more than the \
         {max} a simulation records"
    )]
    TooLong {
        /// The scenario's name.
        scenario: String,
        /// Its duration in s.
        duration_s: f64,
        /// Its control periods.
        cycles: u64,
        /// [`MAX_CYCLES`].
        max: u64,
    },
    /// A cycle failed (the in-process controller did not answer, which it always does).
    #[error("cycle {seq} failed")]
    Cycle {
        /// The cycle.
        seq: u64,
        /// Why.
        #[source]
        source: PlantProcessError,
    },
}

/// Everything that happened in one cycle `k` (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CycleRecord {
    /// The plant's measurement `m_k` at `t_k`.
    pub measurement: Measurement,
    /// The scenario's setpoint of sample `k`.
    pub setpoint: Setpoint,
    /// The controller's answer `a_k`, applied over period `k+1`.
    pub actuation: Actuation,
    /// The controller's telemetry of sample `k`.
    pub state: ControllerState,
    /// The plant's true state at `t_k` (its `u_applied_dq_v` is the mean voltage of period
    /// `k-1`, which `a_{k-2}` commanded).
    pub truth: PlantTruth,
    /// Wall-clock duration of the controller's `feedback` call in ns (measured around it:
    /// EKF + RTI feedback + output stage, the sample-to-actuation latency).
    pub feedback_call_ns: u64,
    /// Wall-clock duration of the controller's `prepare` call in ns (measured around it).
    pub prepare_call_ns: u64,
}

impl CycleRecord {
    /// The sampling instant `t_k` in s.
    pub fn t_s(&self) -> f64 {
        self.truth.t_s
    }

    /// `|i_ref - i_true|` at `t_k` in A: the controller's current reference of sample `k`
    /// against the plant's true current at the same instant.
    pub fn current_error_a(&self) -> f64 {
        let d = self.state.i_ref_dq_a[0] - self.truth.i_dq_a[0];
        let q = self.state.i_ref_dq_a[1] - self.truth.i_dq_a[1];
        d.hypot(q)
    }

    /// `|u_cmd|` in V: the magnitude of the commanded dq voltage.
    pub fn u_cmd_abs_v(&self) -> f64 {
        self.state.u_cmd_dq_v[0].hypot(self.state.u_cmd_dq_v[1])
    }

    /// Whether the commanded dq voltage lies outside the dq safety hexagon of the measured
    /// DC-link voltage the controller used ([`rsm_inverter::is_in_safety_hexagon_dq`],
    /// exact, boundary included as inside).
    pub fn outside_safety_hexagon(&self) -> bool {
        !is_in_safety_hexagon_dq(&self.state.u_cmd_dq_v.into(), self.state.u_dc_v)
    }

    /// Whether the commanded dq voltage exceeds the disk `u_dc/sqrt(3)` (the controller's
    /// `OUTSIDE_DISK` flag: by more than a relative 1e-9).
    pub fn outside_disk(&self) -> bool {
        self.actuation.status & actuation_status::OUTSIDE_DISK != 0
    }

    /// Whether the SVM had to limit the reference to the inverter hexagon (`HEXAGON_LIMITED`).
    pub fn inverter_hexagon_limited(&self) -> bool {
        self.actuation.status & actuation_status::HEXAGON_LIMITED != 0
    }

    /// Whether the controller's solver failed and it sent its safe fallback (`SOLVER_FAILED`).
    pub fn solver_failed(&self) -> bool {
        self.actuation.status & actuation_status::SOLVER_FAILED != 0
    }

    /// Whether the command is voltage-saturated: `|u_cmd| >= fraction * u_dc/sqrt(3)` with
    /// the measured DC-link voltage the controller used.
    pub fn voltage_saturated(&self, fraction: f64) -> bool {
        self.u_cmd_abs_v() >= fraction * disk_radius_v(self.state.u_dc_v)
    }

    /// Controller compute time of the cycle in ns: `feedback` + `prepare` calls.
    pub fn compute_ns(&self) -> u64 {
        self.feedback_call_ns.saturating_add(self.prepare_call_ns)
    }

    /// The bits of every deterministic number of the record (all fields except the
    /// actuation's timestamps and stage durations and the call durations), in a fixed
    /// order: measurement, setpoint, actuation, controller state, truth. Two runs of the
    /// same inputs give equal arrays, cycle by cycle.
    pub fn bits(&self) -> [u64; RECORD_WORDS] {
        let mut words = [0; RECORD_WORDS];
        let parts: [&[u64]; 5] = [
            &self.measurement.value_bits(),
            &self.setpoint.value_bits(),
            &self.actuation.value_bits(),
            &self.state.value_bits(),
            &self.truth.value_bits(),
        ];
        let mut at = 0;
        for part in parts {
            words[at..at + part.len()].copy_from_slice(part);
            at += part.len();
        }
        words
    }
}

/// The setpoint of sample `seq` of `scenario`: the torque reference at `t = seq * period_s`
/// (the same bits as the plant's time of that sampling instant) and the scenario's speed
/// reference. Allocation-free (the HIL controller computes it from the measurement's `seq`).
pub fn setpoint_at(scenario: &Scenario, seq: u64, period_s: f64) -> Setpoint {
    let t_s = seq as f64 * period_s;
    Setpoint {
        seq,
        torque_ref_nm: scenario.torque_ref_at(t_s),
        speed_ref_rad_s: scenario.speed_ref_rad_s,
    }
}

/// The number of control periods of `scenario`: its duration over `period_s`, rounded up
/// (a ratio within 1e-6 of a whole number counts as that number).
pub fn cycle_count(scenario: &Scenario, period_s: f64) -> f64 {
    let ratio = scenario.duration_s() / period_s;
    if (ratio - ratio.round()).abs() <= 1e-6 {
        ratio.round()
    } else {
        ratio.ceil()
    }
}

/// The lockstep closed loop of one scenario (see the module documentation): the one
/// plant-side cycle ([`crate::hil::cycle::CycleLoop`], lockstep pacing) of the emulator side
/// ([`EmulatorSide`], as in the `plant` process) over a link to a controller called in place
/// ([`InProcessLink`]).
#[derive(Debug)]
pub struct Simulation {
    /// The plant side: the emulator with sample `k` of the next cycle and `a_{k-1}` (applied
    /// when the next cycle closes cycle `k-1`).
    side: EmulatorSide,
    link: InProcessLink,
    cycle_loop: CycleLoop,
    pacing: Pacing,
    scenario: Scenario,
    period_s: f64,
    cycles: u64,
}

impl Simulation {
    /// The bench of `config` (plant, inverter model, controller) with `machine` running
    /// `scenario`; the plant starts as `plant.start` says, at the scenario's speed reference
    /// with `at_speed`.
    pub fn new(
        config: &Config,
        machine: &MachineData,
        scenario: Scenario,
    ) -> Result<Self, SimulationError> {
        let problems = config.problems();
        if !problems.is_empty() {
            return Err(ConfigError::Invalid {
                path: config.file().to_path_buf(),
                problems,
            }
            .into());
        }
        let plant = Plant::new(config, machine, scenario.speed_ref_rad_s)?;
        let controller = build_controller(config, machine)?;
        Self::from_parts(config, plant, controller, scenario)
    }

    /// The closed loop of an already built plant (at its start) and controller, with the
    /// miss policy of `config` (never used: the in-process controller always answers).
    pub fn from_parts(
        config: &Config,
        plant: Plant,
        controller: Controller,
        scenario: Scenario,
    ) -> Result<Self, SimulationError> {
        let period_s = plant.period_s();
        let cycles = cycle_count(&scenario, period_s);
        if cycles.is_nan() || cycles > MAX_CYCLES as f64 {
            return Err(SimulationError::TooLong {
                duration_s: scenario.duration_s(),
                scenario: scenario.name,
                cycles: cycles as u64,
                max: MAX_CYCLES,
            });
        }
        let pacing = Pacing::Lockstep;
        Ok(Self {
            side: EmulatorSide::new(config, &scenario, plant, &pacing),
            link: InProcessLink::new(controller),
            // Also past the scenario's end ([`Simulation::step`]).
            cycle_loop: CycleLoop::new(u64::MAX),
            pacing,
            scenario,
            period_s,
            cycles: cycles as u64,
        })
    }

    /// The scenario.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// The controller.
    pub fn controller(&self) -> &Controller {
        self.link.controller()
    }

    /// The plant.
    pub fn plant(&self) -> &Plant {
        self.side.emulator().plant()
    }

    /// The control period T_s in s.
    pub fn period_s(&self) -> f64 {
        self.period_s
    }

    /// The number of cycles of the scenario ([`cycle_count`]).
    pub fn cycles(&self) -> u64 {
        self.cycles
    }

    /// The index `k` of the next cycle.
    pub fn next_cycle(&self) -> u64 {
        self.side.emulator().measurement().seq
    }

    /// Whether every cycle of the scenario has run.
    pub fn is_finished(&self) -> bool {
        self.next_cycle() >= self.cycles
    }

    /// Runs cycle `k` (also past the scenario's end: the last torque holds): one step of the
    /// plant-side cycle. No allocation.
    pub fn step(&mut self) -> Result<CycleRecord, SimulationError> {
        let seq = self.next_cycle();
        let failed = |source| SimulationError::Cycle { seq, source };
        match self.cycle_loop.step(
            &self.scenario,
            &mut self.side,
            &mut self.link,
            &mut self.pacing,
        ) {
            Ok(Step::Cycle(_)) => self
                .link
                .last_record()
                .copied()
                .ok_or_else(|| failed(PlantProcessError::Link("no sample published".into()))),
            Ok(Step::Finished) => Err(failed(PlantProcessError::Link(
                "the plant-side cycle ended".into(),
            ))),
            Err(source) => Err(failed(source)),
        }
    }

    /// Runs the remaining cycles of the scenario and returns the whole run.
    pub fn run(mut self) -> Result<SimulationRun, SimulationError> {
        let remaining = self.cycles.saturating_sub(self.next_cycle());
        let mut records = Vec::with_capacity(usize::try_from(remaining).unwrap_or(0));
        while !self.is_finished() {
            records.push(self.step()?);
        }
        Ok(SimulationRun {
            controller: match self.controller() {
                Controller::Nmpc(_) => ControllerKind::Nmpc,
                Controller::Pi(_) => ControllerKind::Pi,
            },
            vsi: self.plant().params().vsi,
            period_s: self.period_s,
            scenario: self.scenario,
            records,
        })
    }
}

/// A finished run: what ran and every cycle.
#[derive(Debug, Clone)]
pub struct SimulationRun {
    /// The controller that ran.
    pub controller: ControllerKind,
    /// The plant's inverter model.
    pub vsi: VsiModel,
    /// The control period T_s in s.
    pub period_s: f64,
    /// The scenario.
    pub scenario: Scenario,
    /// Every cycle, `k = 0, 1, ...`.
    pub records: Vec<CycleRecord>,
}

/// Runs `scenario` on the bench of `config` and `machine` (see [`Simulation::new`]).
pub fn simulate(
    config: &Config,
    machine: &MachineData,
    scenario: Scenario,
) -> Result<SimulationRun, SimulationError> {
    Simulation::new(config, machine, scenario)?.run()
}

/// The lowercase name of a controller kind, as in the configuration (`nmpc`, `pi`).
pub fn controller_name(kind: ControllerKind) -> &'static str {
    match kind {
        ControllerKind::Nmpc => "nmpc",
        ControllerKind::Pi => "pi",
    }
}

/// The lowercase name of an inverter model, as in the configuration (`average`, `switching`).
pub fn vsi_name(vsi: VsiModel) -> &'static str {
    match vsi {
        VsiModel::Average => "average",
        VsiModel::Switching => "switching",
    }
}
