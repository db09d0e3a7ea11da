//! `[run]` and `[recording]`: the HIL process set (architecture §1-2).

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::check::Checker;

/// How the plant paces the run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RunMode {
    /// The plant wakes at absolute deadlines of 1/`rate_hz` (CLOCK_MONOTONIC), as a PWM
    /// interrupt; late actuations are deadline misses.
    Realtime,
    /// The plant waits for actuation k before simulating period k: deterministic,
    /// bit-reproducible, as fast as the machine allows.
    Lockstep,
}

/// What the plant applies over a period whose actuation did not arrive in time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MissPolicy {
    /// Hold the last actuation.
    Hold,
    /// Apply the zero voltage vector.
    Zero,
}

/// How the controller waits for the next measurement.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WaitStrategy {
    /// Busy-poll (lowest latency, one CPU fully used).
    Spin,
    /// Block on an event notification (frees the CPU, wake-up latency of tens of us).
    Event,
    /// Sleep until `spin_margin_s` before the expected sample, then busy-poll.
    SleepSpin,
}

/// `[run]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunConfig {
    /// Control and PWM rate in Hz, in (0, 1e5]. Default 4000 (T_s = 250 us).
    pub rate_hz: f64,
    /// `realtime` (default) or `lockstep`.
    pub mode: RunMode,
    /// Scenario: a name (a file `<name>.toml` in `scenarios_directory`) or a path to a
    /// TOML file (contains `/` or ends in `.toml`; relative to the configuration file's
    /// directory). Default `paper-157`.
    pub scenario: String,
    /// Directory of the named scenarios, relative to the configuration file's directory.
    /// Default `scenarios`.
    pub scenarios_directory: PathBuf,
    /// Budget of the turnaround (sample to actuation received) in s, in (0, 1/rate_hz].
    /// Default 250e-6.
    pub deadline_budget_s: f64,
    /// `hold` (default) or `zero`.
    pub miss_policy: MissPolicy,
    /// After this many consecutive misses the plant goes to the safe state (zero voltage,
    /// load torque off) and the run stops with an error; in 1..=1000000. Default 10.
    pub max_consecutive_misses: u64,
    /// `[run.controller_wait]`.
    pub controller_wait: ControllerWaitConfig,
    /// `[run.realtime]`.
    pub realtime: RealtimeConfig,
}

impl Default for RunConfig {
    fn default() -> Self {
        Self {
            rate_hz: 4000.0,
            mode: RunMode::Realtime,
            scenario: "paper-157".to_owned(),
            scenarios_directory: PathBuf::from("scenarios"),
            deadline_budget_s: 250e-6,
            miss_policy: MissPolicy::Hold,
            max_consecutive_misses: 10,
            controller_wait: ControllerWaitConfig::default(),
            realtime: RealtimeConfig::default(),
        }
    }
}

impl RunConfig {
    /// The control and PWM period T_s = 1/`rate_hz` in s.
    pub fn period_s(&self) -> f64 {
        1.0 / self.rate_hz
    }
}

/// `[run.controller_wait]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerWaitConfig {
    /// `spin`, `event` (default: fewest deadline misses measured without SCHED_FIFO on
    /// a 2-vCPU machine, see the README) or `sleep_spin`.
    pub strategy: WaitStrategy,
    /// For `sleep_spin`: how long before the expected sample the controller stops
    /// sleeping, in s, in [0, 1/rate_hz). Default 100e-6.
    pub spin_margin_s: f64,
}

impl Default for ControllerWaitConfig {
    fn default() -> Self {
        Self {
            strategy: WaitStrategy::Event,
            spin_margin_s: 100e-6,
        }
    }
}

/// `[run.realtime]`: operating-system real-time options; each one that the system does
/// not permit is skipped with a warning.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct RealtimeConfig {
    /// SCHED_FIFO priority of the plant and the controller, in 0..=99; 0 = normal
    /// scheduling (default). The recorder always runs with normal scheduling.
    pub sched_fifo_priority: u64,
    /// Lock all memory of the plant and the controller (mlockall). Default `false`.
    pub mlockall: bool,
    /// CPUs the plant may run on, each in 0..=1023; empty = no pinning (default).
    pub plant_cpus: Vec<usize>,
    /// CPUs the controller may run on; as `plant_cpus`.
    pub controller_cpus: Vec<usize>,
    /// CPUs the recorder may run on; as `plant_cpus`.
    pub recorder_cpus: Vec<usize>,
}

/// `[recording]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecordingConfig {
    /// Record the run (one MCAP file). Default `true`.
    pub enabled: bool,
    /// Directory of the recordings, relative to the configuration file's directory.
    /// Default `../recordings` (the repository's `recordings/` for `config/default.toml`).
    pub directory: PathBuf,
}

impl Default for RecordingConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            directory: PathBuf::from("../recordings"),
        }
    }
}

impl RunConfig {
    /// Range checks of `[run]` and its subsections.
    pub(crate) fn check(&self, checker: &mut Checker) {
        let mut s = checker.section("run");
        s.positive("rate_hz", self.rate_hz, 1e5);
        let period_s = self.period_s();
        let period_known = self.rate_hz.is_finite() && self.rate_hz > 0.0;
        if self.scenario.trim().is_empty() {
            s.problem(
                "scenario",
                "\"\"",
                "must name a scenario or a scenario file",
            );
        }
        s.positive("deadline_budget_s", self.deadline_budget_s, 1.0);
        if period_known && self.deadline_budget_s > period_s {
            s.problem(
                "deadline_budget_s",
                self.deadline_budget_s,
                format!("must be <= the period 1/run.rate_hz = {period_s} s"),
            );
        }
        s.int_range(
            "max_consecutive_misses",
            self.max_consecutive_misses,
            1,
            1_000_000,
        );
        let mut s = checker.section("run.controller_wait");
        s.non_negative("spin_margin_s", self.controller_wait.spin_margin_s, 1.0);
        if period_known && self.controller_wait.spin_margin_s >= period_s {
            s.problem(
                "spin_margin_s",
                self.controller_wait.spin_margin_s,
                format!("must be < the period 1/run.rate_hz = {period_s} s"),
            );
        }
        let realtime = &self.realtime;
        let mut s = checker.section("run.realtime");
        s.int_range("sched_fifo_priority", realtime.sched_fifo_priority, 0, 99);
        for (name, cpus) in [
            ("plant_cpus", &realtime.plant_cpus),
            ("controller_cpus", &realtime.controller_cpus),
            ("recorder_cpus", &realtime.recorder_cpus),
        ] {
            for (i, &cpu) in cpus.iter().enumerate() {
                s.int_range(&format!("{name}[{i}]"), cpu as u64, 0, 1023);
                if cpus.get(..i).is_some_and(|before| before.contains(&cpu)) {
                    s.problem(&format!("{name}[{i}]"), cpu, "is listed twice");
                }
            }
        }
    }
}
