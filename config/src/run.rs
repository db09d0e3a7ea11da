//! `[run]` and `[recording]`: the HIL process set (architecture §1-2).

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::check::Checker;
use crate::range::RealRange;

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

/// How plant and controller wait for each other's samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WaitStrategy {
    /// Poll and `sched_yield` between polls: the hand-off between plant and controller
    /// placed on one CPU (`run.realtime.placement = "shared_cpu"`), about 1.3 us.
    Yield,
    /// Poll for `futex_spin_s`, then sleep on a futex in shared memory (frees the CPU;
    /// 1.8 us hand-off on one CPU, 10-20 us across CPUs).
    Futex,
    /// Block on iceoryx2's event (unix datagram socket; frees the CPU, tens of us).
    Event,
    /// Busy-poll (lowest latency on a CPU of its own, which it uses fully).
    Spin,
    /// Realtime only: sleep until `spin_margin_s` before the expected sample, then busy-poll.
    SleepSpin,
}

impl WaitStrategy {
    /// The strategy's name in the configuration file.
    pub const fn name(self) -> &'static str {
        match self {
            WaitStrategy::Yield => "yield",
            WaitStrategy::Futex => "futex",
            WaitStrategy::Event => "event",
            WaitStrategy::Spin => "spin",
            WaitStrategy::SleepSpin => "sleep_spin",
        }
    }
}

/// Where the processes of a run are placed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Placement {
    /// Plant (or bridge) and controller share the highest CPU the run may use, the
    /// recorder and the other tools get the remaining ones; only on a machine (or
    /// affinity mask) with at least 2 CPUs, and only for processes whose CPU list is empty.
    SharedCpu,
    /// No pinning beyond the CPU lists.
    None,
}

/// `[run]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunConfig {
    /// Control and PWM rate in Hz, in (0, 1e5] ([`RunConfig::RATE_HZ`]). Default 4000
    /// (T_s = 250 us).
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
    /// `[run.wait]`.
    pub wait: WaitConfig,
    /// `[run.realtime]`.
    pub realtime: RealtimeConfig,
    /// `[run.bridge]`.
    pub bridge: BridgeConfig,
    /// `[run.controller_wait]` of configurations written before `[run.wait]` existed (the
    /// recordings of earlier versions store them): read, never written; see
    /// [`RunConfig::migrate`].
    #[serde(default, skip_serializing)]
    pub controller_wait: Option<LegacyControllerWait>,
}

/// `[run.controller_wait]` of earlier versions: `strategy` (spin, event, sleep_spin) and
/// `spin_margin_s` of realtime runs; lockstep always waited by the event.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LegacyControllerWait {
    /// The realtime strategy.
    pub strategy: WaitStrategy,
    /// The sleep-then-spin margin in s.
    #[serde(default = "legacy_spin_margin_s")]
    pub spin_margin_s: f64,
}

fn legacy_spin_margin_s() -> f64 {
    100e-6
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
            wait: WaitConfig::default(),
            realtime: RealtimeConfig::default(),
            bridge: BridgeConfig::default(),
            controller_wait: None,
        }
    }
}

impl RunConfig {
    /// Moves a `[run.controller_wait]` of an earlier version into `[run.wait]`: its
    /// strategy becomes `realtime`, `lockstep` becomes `event` (what those versions did).
    pub(crate) fn migrate(&mut self) {
        if let Some(legacy) = self.controller_wait.take() {
            self.wait.realtime = legacy.strategy;
            self.wait.spin_margin_s = legacy.spin_margin_s;
            self.wait.lockstep = WaitStrategy::Event;
        }
    }

    /// The control and PWM period T_s = 1/`rate_hz` in s.
    pub fn period_s(&self) -> f64 {
        1.0 / self.rate_hz
    }

    /// Sets `rate_hz` and, for a finite positive rate, caps what must fit in its period:
    /// `deadline_budget_s` at one period, `wait.spin_margin_s` and `wait.futex_spin_s` at
    /// half a period (the values of a file written for a slower rate would be out of range).
    /// [`crate::Config::set_rate_hz`] also fits the plant's step. Any other rate is left for
    /// [`crate::Config::problems`] to report.
    pub fn set_rate_hz(&mut self, rate_hz: f64) {
        self.rate_hz = rate_hz;
        if rate_hz.is_finite() && rate_hz > 0.0 {
            let period_s = self.period_s();
            self.deadline_budget_s = self.deadline_budget_s.min(period_s);
            self.wait.spin_margin_s = self.wait.spin_margin_s.min(0.5 * period_s);
            self.wait.futex_spin_s = self.wait.futex_spin_s.min(0.5 * period_s);
        }
    }
}

/// `[run.wait]`: how plant (or bridge) and controller wait for each other.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WaitConfig {
    /// Strategy in realtime runs. Default `yield` (with the shared-CPU placement: the
    /// lowest turnaround and fewest misses measured without SCHED_FIFO on a 2-vCPU VM,
    /// README "Wait strategies").
    pub realtime: WaitStrategy,
    /// Strategy in lockstep runs (`sleep_spin` is not available: lockstep has no expected
    /// instant). Default `yield`.
    pub lockstep: WaitStrategy,
    /// For `sleep_spin`: how long before the expected sample the controller stops
    /// sleeping, in s, in [0, 1/rate_hz). Default 100e-6.
    pub spin_margin_s: f64,
    /// For `futex`: how long to poll before sleeping, in s, in [0, 1/rate_hz). Default 0
    /// (with plant and controller on one CPU, polling only delays the other side).
    pub futex_spin_s: f64,
}

impl Default for WaitConfig {
    fn default() -> Self {
        Self {
            realtime: WaitStrategy::Yield,
            lockstep: WaitStrategy::Yield,
            spin_margin_s: 100e-6,
            futex_spin_s: 0.0,
        }
    }
}

impl WaitConfig {
    /// The strategy of `mode`.
    pub fn strategy(&self, mode: RunMode) -> WaitStrategy {
        match mode {
            RunMode::Realtime => self.realtime,
            RunMode::Lockstep => self.lockstep,
        }
    }
}

/// `[run.realtime]`: operating-system real-time options; each one that the system does
/// not permit is skipped with a warning.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RealtimeConfig {
    /// `shared_cpu` (default) or `none`; see [`Placement`].
    pub placement: Placement,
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

impl RealtimeConfig {
    /// The settings that put plant and controller on one and the same CPU for sure, as the
    /// configuration writes them: the shared-CPU placement with neither CPU list given, or
    /// both lists the same single CPU. `None` when they may run on different CPUs.
    pub fn one_cpu_for_plant_and_controller(&self) -> Option<String> {
        if self.placement == Placement::SharedCpu
            && self.plant_cpus.is_empty()
            && self.controller_cpus.is_empty()
        {
            return Some("run.realtime.placement = \"shared_cpu\"".to_owned());
        }
        match (self.plant_cpus.as_slice(), self.controller_cpus.as_slice()) {
            ([plant], [controller]) if plant == controller => Some(format!(
                "run.realtime.plant_cpus = controller_cpus = [{plant}]"
            )),
            _ => None,
        }
    }
}

impl Default for RealtimeConfig {
    fn default() -> Self {
        Self {
            placement: Placement::SharedCpu,
            sched_fifo_priority: 0,
            mlockall: false,
            plant_cpus: Vec::new(),
            controller_cpus: Vec::new(),
            recorder_cpus: Vec::new(),
        }
    }
}

/// `[run.bridge]`: the I/O bridge's limits (`rsm-hil run --plant bridge`; wire protocol
/// v1, docs/wire-protocol.md).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BridgeConfig {
    /// Periods without a frame from the board after which the bridge gives it up and the
    /// run stops naming its address (realtime; lockstep waits 5 s), in 1..=1000000.
    /// Default 200 (50 ms at 4 kHz: above the host stalls of a shared 2-vCPU VM, up to
    /// about 15 ms, and within the 100 ms in which a dead board must be named).
    pub silence_periods: u64,
    /// The board's watchdog, sent in the HELLO: periods without a valid frame from the
    /// host after which the board enters its safe state, in 1..=1000000. Default 400
    /// (100 ms at 4 kHz; a dead host is caught earlier by `run.max_consecutive_misses`,
    /// the watchdog covers a host that sends nothing at all).
    pub watchdog_periods: u64,
}

impl Default for BridgeConfig {
    fn default() -> Self {
        Self {
            silence_periods: 200,
            watchdog_periods: 400,
        }
    }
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
    /// Valid `rate_hz`.
    pub const RATE_HZ: RealRange = RealRange::Positive { max: 1e5 };
    /// Valid sampling period 1/`rate_hz` in s as the consumers take it (PI, speed filter):
    /// finite and > 0. Not a key: a `rate_hz` within [`Self::RATE_HZ`] gives a period of at
    /// least 1e-5 s; a period built in code needs only this.
    pub const PERIOD_S: RealRange = RealRange::Positive { max: f64::MAX };

    /// Range checks of `[run]` and its subsections.
    pub(crate) fn check(&self, checker: &mut Checker) {
        let mut s = checker.section("run");
        s.real("rate_hz", self.rate_hz, Self::RATE_HZ);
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
        let mut s = checker.section("run.wait");
        for (name, value) in [
            ("spin_margin_s", self.wait.spin_margin_s),
            ("futex_spin_s", self.wait.futex_spin_s),
        ] {
            s.non_negative(name, value, 1.0);
            if period_known && value >= period_s {
                s.problem(
                    name,
                    value,
                    format!("must be < the period 1/run.rate_hz = {period_s} s"),
                );
            }
        }
        if self.wait.lockstep == WaitStrategy::SleepSpin {
            s.problem(
                "lockstep",
                "\"sleep_spin\"",
                "is not available in lockstep (no expected instant): use yield, futex, event or spin",
            );
        }
        // A busy-polling side never gives up its CPU: on the CPU it shares with the other
        // side, that side runs only when the scheduler preempts the poller (milliseconds),
        // and every cycle misses its deadline (measured: turnaround 4.3 ms at 4 kHz).
        if let Some(setting) = self.realtime.one_cpu_for_plant_and_controller() {
            // (`sleep_spin` in lockstep is a problem of its own, above.)
            for (name, strategy) in [
                ("realtime", self.wait.realtime),
                ("lockstep", self.wait.lockstep),
            ] {
                let polls = strategy == WaitStrategy::Spin
                    || (name == "realtime" && strategy == WaitStrategy::SleepSpin);
                if polls {
                    s.problem(
                        name,
                        format!("{:?}", strategy.name()),
                        format!(
                            "busy-polls, and {setting} puts plant and controller on one CPU, where \
                             the polling side starves the other: use \"yield\" or \"futex\", or \
                             give plant and controller CPUs of their own \
                             (run.realtime.placement = \"none\", or different \
                             run.realtime.plant_cpus and controller_cpus)"
                        ),
                    );
                }
            }
        }
        let mut s = checker.section("run.bridge");
        s.int_range("silence_periods", self.bridge.silence_periods, 1, 1_000_000);
        s.int_range(
            "watchdog_periods",
            self.bridge.watchdog_periods,
            1,
            1_000_000,
        );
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
