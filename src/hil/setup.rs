//! What every process of the set needs: its common arguments, the run's configuration,
//! machine data and scenario, the wait strategy and the real-time options of its role.

use std::path::PathBuf;

use clap::Args;
use rsm_config::{Config, ConfigError, Scenario};
use rsm_ipc::realtime::{RealtimeError, RealtimeOptions, RealtimeWarning};
use rsm_ipc::{RunId, WaitStrategy};
use rsm_machine::fem::{MachineData, MachineDataError};

/// Arguments every process takes.
#[derive(Debug, Clone, Args)]
pub struct ProcessArgs {
    /// Run configuration (the launcher passes the resolved configuration of the run).
    #[arg(long, value_name = "FILE", default_value = "config/default.toml")]
    pub config: PathBuf,
    /// Run id: part of every service name, so parallel runs never share a service. The
    /// processes of one run must get the same id.
    #[arg(long, value_name = "ID")]
    pub run_id: String,
}

/// Failure to set a process up.
#[derive(Debug, thiserror::Error)]
pub enum SetupError {
    /// The configuration or the scenario is invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The machine data file could not be loaded.
    #[error("{config}: machine.data_file: {source}")]
    Machine {
        /// The configuration file.
        config: PathBuf,
        /// The reason.
        #[source]
        source: MachineDataError,
    },
    /// The run id is invalid.
    #[error("--run-id: {0}")]
    RunId(#[from] rsm_ipc::names::RunIdError),
    /// A real-time option is invalid.
    #[error("{config}: run.realtime: {source}")]
    Realtime {
        /// The configuration file.
        config: PathBuf,
        /// The reason.
        #[source]
        source: RealtimeError,
    },
}

/// The configuration, machine data, scenario and run id of a process.
#[derive(Debug, Clone)]
pub struct ProcessSetup {
    /// The run configuration.
    pub config: Config,
    /// The machine data of `machine.data_file`.
    pub machine: MachineData,
    /// The scenario `run.scenario`.
    pub scenario: Scenario,
    /// The run id.
    pub run_id: RunId,
}

impl ProcessSetup {
    /// Loads everything `args` name.
    pub fn load(args: &ProcessArgs) -> Result<Self, SetupError> {
        let run_id = RunId::new(&args.run_id)?;
        let config = Config::load(&args.config)?;
        let (machine, scenario) = crate::loader::machine_and_scenario(&config)?;
        Ok(Self {
            config,
            machine,
            scenario,
            run_id,
        })
    }

    /// The control period in ns.
    pub fn period_ns(&self) -> u64 {
        (self.config.run.period_s() * 1e9).round() as u64
    }

    /// The wait strategy of the controller in the run's mode (`[run.wait]`).
    pub fn wait_strategy(&self) -> WaitStrategy {
        let wait = &self.config.run.wait;
        match wait.strategy(self.config.run.mode) {
            rsm_config::WaitStrategy::Yield => WaitStrategy::Yield,
            rsm_config::WaitStrategy::Futex => WaitStrategy::Futex {
                spin_ns: (wait.futex_spin_s * 1e9).round() as u64,
            },
            rsm_config::WaitStrategy::Event => WaitStrategy::Event,
            rsm_config::WaitStrategy::Spin => WaitStrategy::Spin,
            rsm_config::WaitStrategy::SleepSpin => WaitStrategy::SleepThenSpin {
                margin_ns: (wait.spin_margin_s * 1e9).round() as u64,
            },
        }
    }

    /// The wait strategy of the plant side (plant or bridge) for the actuations: the
    /// controller's, but sleep-then-spin spins (the plant knows no expected instant of an
    /// actuation before its own deadline).
    pub fn plant_wait_strategy(&self) -> WaitStrategy {
        match self.wait_strategy() {
            WaitStrategy::SleepThenSpin { .. } => WaitStrategy::Spin,
            other => other,
        }
    }

    /// Applies the `[run.realtime]` options of `role` to the calling thread and returns
    /// the warnings of the settings the system refused. The recorder never gets SCHED_FIFO
    /// or locked memory; plant and controller get a timer slack of 1 ns. A CPU list is the
    /// thread's affinity set.
    pub fn apply_realtime(&self, role: Role) -> Result<Vec<RealtimeWarning>, SetupError> {
        let rt = &self.config.run.realtime;
        let allowed = rsm_ipc::realtime::allowed_cpus();
        let cpus = placed_cpus(rt, role, allowed.as_deref());
        let real_time = role != Role::Recorder;
        let options = RealtimeOptions {
            fifo_priority: (real_time && rt.sched_fifo_priority > 0)
                .then(|| i32::try_from(rt.sched_fifo_priority).unwrap_or(i32::MAX)),
            lock_memory: real_time && rt.mlockall,
            cpus,
            timer_slack_ns: real_time.then_some(1),
        };
        rsm_ipc::realtime::apply(&options).map_err(|source| SetupError::Realtime {
            config: self.config.file().to_path_buf(),
            source,
        })
    }
}

/// The CPUs `role` runs on: its `[run.realtime]` list, or with the `shared_cpu` placement
/// and an empty list, from the CPUs the process may use (`allowed`, at least 2): the
/// highest one for plant and controller (their hand-off stays on one CPU), the others for
/// the recorder. Empty: no pinning.
pub fn placed_cpus(
    rt: &rsm_config::RealtimeConfig,
    role: Role,
    allowed: Option<&[usize]>,
) -> Vec<usize> {
    let listed = match role {
        Role::Plant => &rt.plant_cpus,
        Role::Controller => &rt.controller_cpus,
        Role::Recorder => &rt.recorder_cpus,
    };
    if !listed.is_empty() || rt.placement == rsm_config::Placement::None {
        return listed.clone();
    }
    match allowed.and_then(<[usize]>::split_last) {
        Some((&shared, others)) if !others.is_empty() => match role {
            Role::Plant | Role::Controller => vec![shared],
            Role::Recorder => others.to_vec(),
        },
        _ => Vec::new(),
    }
}

/// The CPUs of the processes beside plant, controller and recorder that must keep off the
/// real-time CPU (the live process, and the launcher once the set is started):
/// `run.realtime.recorder_cpus` if set; otherwise, when the controller (or the plant) is
/// pinned, the allowed CPUs without the controller's and the plant's (without the
/// controller's only, if that leaves none); otherwise the placement's choice for the
/// recorder ([`placed_cpus`]). Empty: no pinning.
pub fn tool_cpus(rt: &rsm_config::RealtimeConfig) -> Vec<usize> {
    if !rt.recorder_cpus.is_empty() {
        return rt.recorder_cpus.clone();
    }
    if rt.controller_cpus.is_empty() && rt.plant_cpus.is_empty() {
        // The placement's choice for the recorder (`shared_cpu`: off plant and controller).
        return placed_cpus(
            rt,
            Role::Recorder,
            rsm_ipc::realtime::allowed_cpus().as_deref(),
        );
    }
    let allowed = rsm_ipc::realtime::allowed_cpus().unwrap_or_default();
    let off = |busy: &[&Vec<usize>]| -> Vec<usize> {
        allowed
            .iter()
            .copied()
            .filter(|c| busy.iter().all(|b| !b.contains(c)))
            .collect()
    };
    let free = off(&[&rt.controller_cpus, &rt.plant_cpus]);
    if free.is_empty() {
        off(&[&rt.controller_cpus])
    } else {
        free
    }
}

/// The role of a process in the set.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// The plant emulator, the run's clock.
    Plant,
    /// The current controller.
    Controller,
    /// The recorder and deadline-monitor summary.
    Recorder,
}

impl Role {
    /// The process (binary and iceoryx2 node) name.
    pub const fn name(self) -> &'static str {
        match self {
            Role::Plant => "plant",
            Role::Controller => "controller",
            Role::Recorder => "recorder",
        }
    }
}

/// Prints each warning on stderr, prefixed with the process name.
pub fn report_warnings(role: Role, warnings: &[RealtimeWarning]) {
    for w in warnings {
        eprintln!("{}: warning: {w}", role.name());
    }
}

/// An iceoryx2 operation of a process failed.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// The node could not be created.
    #[error(transparent)]
    Node(#[from] rsm_ipc::services::NodeCreateError),
    /// A publisher could not be created.
    #[error(transparent)]
    Publisher(#[from] rsm_ipc::services::PublisherCreateError),
    /// A subscriber could not be created.
    #[error(transparent)]
    Subscriber(#[from] rsm_ipc::services::SubscriberCreateError),
    /// A waiting subscriber could not be created.
    #[error(transparent)]
    Waiter(#[from] rsm_ipc::wait::WaiterCreateError),
    /// A shared-memory file of the run (doorbell, recorder progress) could not be opened.
    #[error(transparent)]
    SharedMemory(#[from] rsm_ipc::doorbell::DoorbellError),
    /// The wake-up of a stream could not be created.
    #[error(transparent)]
    Wake(#[from] rsm_ipc::wait::WakeCreateError),
    /// An event port could not be created.
    #[error(transparent)]
    EventPort(#[from] rsm_ipc::services::EventPortCreateError),
    /// Publishing failed.
    #[error(transparent)]
    Publish(#[from] rsm_ipc::services::PublishError),
    /// Receiving failed.
    #[error(transparent)]
    Receive(#[from] rsm_ipc::services::ReceiveError),
    /// Waiting failed.
    #[error(transparent)]
    Wait(#[from] rsm_ipc::wait::WaitError),
    /// Notifying failed.
    #[error(transparent)]
    Notify(#[from] rsm_ipc::services::NotifyError),
}

/// Lets `?` turn every error of an iceoryx2 operation (each type [`IpcError`] wraps)
/// into `$target`, through its `From<IpcError>`: the process errors take the `rsm_ipc`
/// errors directly, with a plain `?`.
macro_rules! from_ipc_errors {
    ($target:ty) => {
        $crate::hil::setup::from_ipc_errors!(
            @each $target,
            rsm_ipc::services::NodeCreateError,
            rsm_ipc::services::PublisherCreateError,
            rsm_ipc::services::SubscriberCreateError,
            rsm_ipc::wait::WaiterCreateError,
            rsm_ipc::doorbell::DoorbellError,
            rsm_ipc::wait::WakeCreateError,
            rsm_ipc::services::EventPortCreateError,
            rsm_ipc::services::PublishError,
            rsm_ipc::services::ReceiveError,
            rsm_ipc::wait::WaitError,
            rsm_ipc::services::NotifyError,
        );
    };
    (@each $target:ty, $($source:ty,)*) => {
        $(
            impl From<$source> for $target {
                fn from(e: $source) -> Self {
                    Self::from($crate::hil::setup::IpcError::from(e))
                }
            }
        )*
    };
}
pub(crate) use from_ipc_errors;

#[cfg(test)]
mod tests {
    use super::*;
    use rsm_config::{Placement, RealtimeConfig};

    /// Shared CPU: plant and controller on the highest allowed CPU, the recorder on the
    /// rest; a list wins over the placement; one CPU or `none`: no pinning.
    #[test]
    fn shared_cpu_placement() {
        let rt = RealtimeConfig::default();
        let allowed = [0, 2, 5];
        assert_eq!(placed_cpus(&rt, Role::Plant, Some(&allowed)), vec![5]);
        assert_eq!(placed_cpus(&rt, Role::Controller, Some(&allowed)), vec![5]);
        assert_eq!(placed_cpus(&rt, Role::Recorder, Some(&allowed)), vec![0, 2]);
        assert!(placed_cpus(&rt, Role::Plant, Some(&[3])).is_empty());
        assert!(placed_cpus(&rt, Role::Recorder, Some(&[3])).is_empty());
        assert!(placed_cpus(&rt, Role::Plant, None).is_empty());
        let listed = RealtimeConfig {
            controller_cpus: vec![0],
            ..RealtimeConfig::default()
        };
        assert_eq!(
            placed_cpus(&listed, Role::Controller, Some(&allowed)),
            vec![0]
        );
        assert_eq!(placed_cpus(&listed, Role::Plant, Some(&allowed)), vec![5]);
        let none = RealtimeConfig {
            placement: Placement::None,
            ..RealtimeConfig::default()
        };
        assert!(placed_cpus(&none, Role::Plant, Some(&allowed)).is_empty());
        assert!(placed_cpus(&none, Role::Recorder, Some(&allowed)).is_empty());
    }

    /// A process error takes an `rsm_ipc` error with a plain `?` and prints its message
    /// unchanged (no extra prefix from the wrapping).
    #[test]
    fn process_errors_take_ipc_errors_with_their_message() {
        fn doorbell_error() -> rsm_ipc::doorbell::DoorbellError {
            rsm_ipc::doorbell::DoorbellError::Open {
                path: "/dev/shm/rsm_doorbell".into(),
                source: std::io::Error::from(std::io::ErrorKind::PermissionDenied),
            }
        }
        fn via_question_mark<E: From<rsm_ipc::doorbell::DoorbellError>>() -> Result<(), E> {
            Err(doorbell_error())?
        }
        fn message<E: From<rsm_ipc::doorbell::DoorbellError> + std::fmt::Display>() -> String {
            via_question_mark::<E>()
                .err()
                .map(|e| e.to_string())
                .unwrap_or_default()
        }
        let expected = doorbell_error().to_string();
        assert!(expected.contains("/dev/shm/rsm_doorbell"), "{expected}");
        assert_eq!(message::<crate::hil::plant::PlantProcessError>(), expected);
        assert_eq!(
            message::<crate::hil::controller::ControllerProcessError>(),
            expected
        );
        assert_eq!(message::<crate::hil::recorder::RecorderError>(), expected);
        assert_eq!(message::<crate::hil::live::LiveError>(), expected);
        assert_eq!(
            message::<crate::replay::republish::RepublishError>(),
            expected
        );
    }
}
