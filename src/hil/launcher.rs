//! The launcher of `rsm-hil run`: starts the recorder, the controller and the plant as
//! separate OS processes (the sibling binaries of the running executable) on one run id
//! and one resolved configuration file, waits until each is ready, supervises them, stops
//! them and collects their reports.
//!
//! Stopping: when the plant finishes the scenario, the controller and then the recorder
//! get SIGTERM (the recorder drains its buffers and finishes the file). When any process
//! exits otherwise (a crash, `kill -9`), the launcher names it, gives the plant 40 ms to
//! reach its safe state on its own (if the controller died), stops the plant and the
//! controller (SIGTERM, SIGKILL after [`FAILURE_GRACE`]: nothing of theirs is worth
//! waiting for once a peer has failed, and the rest must stop within 100 ms) and then the
//! recorder, and the run fails.
//! SIGINT or SIGTERM to the launcher stops the plant first, then the controller and the
//! recorder: a clean stop with a complete recording. The children run in their own process
//! group, so a Ctrl-C in the terminal reaches the launcher only and the stop keeps this
//! order.

use std::io::{BufRead, BufReader};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, channel};
use std::time::{Duration, Instant};

use rsm_config::Config;
use rsm_ipc::RunId;

use crate::hil::READY_LINE;
use crate::hil::plant::PlantReport;
use crate::hil::recorder::RecorderSummary;
use crate::hil::setup::Role;

/// How long a process may take to become ready (the NMPC's set-up included).
pub const READY_TIMEOUT: Duration = Duration::from_secs(60);
/// How long the plant and the controller get between SIGTERM and SIGKILL.
pub const STOP_GRACE: Duration = Duration::from_millis(50);
/// How long the plant and the controller get between SIGTERM and SIGKILL after another
/// process failed (a process's orderly exit can take tens of ms on a loaded machine).
pub const FAILURE_GRACE: Duration = Duration::from_millis(5);
/// How long the recorder gets between SIGTERM and SIGKILL (it finishes the file).
pub const RECORDER_GRACE: Duration = Duration::from_secs(10);
/// How long the plant gets to reach its safe state on its own after the controller died.
pub const SAFE_STATE_GRACE: Duration = Duration::from_millis(40);
/// Exit code of the plant when it stopped in the safe state.
pub const SAFE_STATE_EXIT_CODE: u8 = 3;

/// What to launch.
#[derive(Debug, Clone)]
pub struct LaunchOptions {
    /// The resolved configuration (overrides applied).
    pub config: Config,
    /// Cycles to run (default: the scenario's).
    pub cycles: Option<u64>,
    /// The recording to write (none if `None`).
    pub recording: Option<PathBuf>,
    /// Directory of the `plant`, `controller` and `recorder` binaries.
    pub bin_dir: PathBuf,
    /// Run id (default: a fresh one).
    pub run_id: Option<RunId>,
}

/// A process that ended the run abnormally.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ProcessFailure {
    /// The process.
    pub process: &'static str,
    /// Its pid.
    pub pid: u32,
    /// How it ended, e.g. `killed by signal 9` or `exit code 3`.
    pub status: String,
}

/// The outcome of a run.
#[derive(Debug, Clone)]
pub struct RunOutcome {
    /// The run id.
    pub run_id: RunId,
    /// The recorder's summary (none if the recorder did not report).
    pub summary: Option<RecorderSummary>,
    /// The plant's report (none if it did not report).
    pub plant: Option<PlantReport>,
    /// The recording, if one was written.
    pub recording: Option<PathBuf>,
    /// Its size in bytes.
    pub recording_bytes: Option<u64>,
    /// The first process that ended abnormally, if any.
    pub failure: Option<ProcessFailure>,
    /// Further processes that ended abnormally after it.
    pub other_failures: Vec<ProcessFailure>,
    /// Whether SIGINT/SIGTERM to the launcher stopped the run.
    pub interrupted: bool,
    /// From the detection of a failure to the plant and the controller being gone, in ms.
    pub stop_ms: Option<f64>,
    /// Wall-clock duration from the plant's start to its end, in s.
    pub wall_s: f64,
    /// The pids of the processes (plant, controller, recorder).
    pub pids: [u32; 3],
}

/// Failure to launch or supervise.
#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    /// A binary could not be started.
    #[error("cannot start {}: {source}", path.display())]
    Spawn {
        /// The binary.
        path: PathBuf,
        /// The reason.
        #[source]
        source: std::io::Error,
    },
    /// A process ended or timed out before it was ready.
    #[error("{process} did not become ready: {reason}")]
    NotReady {
        /// The process.
        process: &'static str,
        /// What happened.
        reason: String,
    },
    /// The resolved configuration could not be written.
    #[error("cannot write the resolved configuration {}: {reason}", path.display())]
    Config {
        /// The file.
        path: PathBuf,
        /// The reason.
        reason: String,
    },
    /// Waiting for a process failed.
    #[error("cannot wait for {process}: {source}")]
    Wait {
        /// The process.
        process: &'static str,
        /// The reason.
        #[source]
        source: std::io::Error,
    },
}

static STOP_REQUESTED: AtomicBool = AtomicBool::new(false);

extern "C" fn on_stop_signal(_: libc::c_int) {
    STOP_REQUESTED.store(true, Ordering::SeqCst);
}

/// Catches SIGINT and SIGTERM in the launcher (a flag the supervision loop reads).
fn catch_stop_signals() {
    let handler: extern "C" fn(libc::c_int) = on_stop_signal;
    for signal in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
        unsafe { libc::signal(signal, handler as libc::sighandler_t) };
    }
}

/// A supervised child.
struct Proc {
    role: Role,
    child: Child,
    lines: Receiver<String>,
    status: Option<ExitStatus>,
    last_line: Option<String>,
}

impl Proc {
    fn spawn(bin_dir: &Path, role: Role, args: &[String]) -> Result<Self, LaunchError> {
        let path = bin_dir.join(role.name());
        let mut child = Command::new(&path)
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .process_group(0)
            .spawn()
            .map_err(|source| LaunchError::Spawn {
                path: path.clone(),
                source,
            })?;
        let (tx, lines) = channel();
        if let Some(stdout) = child.stdout.take() {
            std::thread::spawn(move || {
                for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                    if tx.send(line).is_err() {
                        break;
                    }
                }
            });
        }
        Ok(Self {
            role,
            child,
            lines,
            status: None,
            last_line: None,
        })
    }

    fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Polls the exit status; returns it once the child has exited.
    fn poll(&mut self) -> Result<Option<ExitStatus>, LaunchError> {
        if self.status.is_none() {
            self.status = self.child.try_wait().map_err(|source| LaunchError::Wait {
                process: self.role.name(),
                source,
            })?;
        }
        Ok(self.status)
    }

    fn wait_ready(&mut self) -> Result<(), LaunchError> {
        let start = Instant::now();
        loop {
            if let Ok(line) = self.lines.recv_timeout(Duration::from_millis(10)) {
                if line == READY_LINE {
                    return Ok(());
                }
                self.last_line = Some(line);
            }
            if let Some(status) = self.poll()? {
                return Err(LaunchError::NotReady {
                    process: self.role.name(),
                    reason: describe(status),
                });
            }
            if start.elapsed() > READY_TIMEOUT {
                return Err(LaunchError::NotReady {
                    process: self.role.name(),
                    reason: format!("no `{READY_LINE}` within {} s", READY_TIMEOUT.as_secs()),
                });
            }
        }
    }

    fn signal(&self, signal: libc::c_int) {
        if self.status.is_none()
            && let Ok(pid) = libc::pid_t::try_from(self.pid())
        {
            // SAFETY: plain system call; the child is not reaped yet, so the pid is ours.
            unsafe { libc::kill(pid, signal) };
        }
    }

    /// SIGTERM, then SIGKILL after `grace`; waits until it has exited.
    fn stop(&mut self, grace: Duration) -> Result<(), LaunchError> {
        self.signal(libc::SIGTERM);
        let start = Instant::now();
        while self.poll()?.is_none() {
            if start.elapsed() > grace {
                self.signal(libc::SIGKILL);
                self.status = Some(self.child.wait().map_err(|source| LaunchError::Wait {
                    process: self.role.name(),
                    source,
                })?);
                break;
            }
            std::thread::sleep(Duration::from_micros(200));
        }
        Ok(())
    }

    /// Waits up to `grace` for the child to exit on its own.
    fn await_exit(&mut self, grace: Duration) -> Result<(), LaunchError> {
        let start = Instant::now();
        while self.poll()?.is_none() && start.elapsed() < grace {
            std::thread::sleep(Duration::from_micros(200));
        }
        Ok(())
    }

    /// The last line the child printed (its JSON report), after it has exited.
    fn report_line(&mut self) -> Option<String> {
        while let Ok(line) = self.lines.recv_timeout(Duration::from_millis(200)) {
            self.last_line = Some(line);
        }
        self.last_line.take()
    }

    /// The child's end as a failure, if it ended unsuccessfully (or at all, with
    /// `any_end`).
    fn failure(&self, any_end: bool) -> Option<ProcessFailure> {
        let status = self.status?;
        (any_end || !status.success()).then(|| ProcessFailure {
            process: self.role.name(),
            pid: self.pid(),
            status: describe(status),
        })
    }
}

/// `exit code N` or `killed by signal N`.
pub fn describe(status: ExitStatus) -> String {
    match (status.code(), status.signal()) {
        (Some(code), _) => format!("exit code {code}"),
        (None, Some(signal)) => format!("killed by signal {signal}"),
        (None, None) => "ended".to_owned(),
    }
}

/// Runs the process set as `options` say; returns when every process has exited.
pub fn launch(options: &LaunchOptions) -> Result<RunOutcome, LaunchError> {
    catch_stop_signals();
    let run_id = options.run_id.clone().unwrap_or_else(RunId::unique);
    let config_path = std::env::temp_dir().join(format!("rsm-hil-{run_id}.toml"));
    let toml = options
        .config
        .to_toml_string()
        .map_err(|e| LaunchError::Config {
            path: config_path.clone(),
            reason: e.to_string(),
        })?;
    std::fs::write(&config_path, toml).map_err(|e| LaunchError::Config {
        path: config_path.clone(),
        reason: e.to_string(),
    })?;
    let result = launch_with(options, &run_id, &config_path);
    // The file is the run's temporary copy; failing to remove it only leaves it behind.
    let _ = std::fs::remove_file(&config_path);
    result
}

/// Starts recorder, controller and plant in this order, each after the previous one is
/// ready.
fn start_set(options: &LaunchOptions, common: &[String]) -> Result<ProcessSet, LaunchError> {
    let mut recorder_args = common.to_vec();
    match &options.recording {
        Some(path) => recorder_args.extend(["--output".to_owned(), path.display().to_string()]),
        None => recorder_args.push("--no-output".to_owned()),
    }
    let mut recorder = Proc::spawn(&options.bin_dir, Role::Recorder, &recorder_args)?;
    if let Err(e) = recorder.wait_ready() {
        let _ = recorder.stop(STOP_GRACE);
        return Err(e);
    }
    let mut controller = match Proc::spawn(&options.bin_dir, Role::Controller, common) {
        Ok(c) => c,
        Err(e) => {
            let _ = recorder.stop(RECORDER_GRACE);
            return Err(e);
        }
    };
    if let Err(e) = controller.wait_ready() {
        let _ = controller.stop(STOP_GRACE);
        let _ = recorder.stop(RECORDER_GRACE);
        return Err(e);
    }
    let mut plant_args = common.to_vec();
    plant_args.extend([
        "--controller-pid".to_owned(),
        controller.pid().to_string(),
        "--expect-subscribers".to_owned(),
        "2".to_owned(),
    ]);
    if let Some(cycles) = options.cycles {
        plant_args.extend(["--cycles".to_owned(), cycles.to_string()]);
    }
    match Proc::spawn(&options.bin_dir, Role::Plant, &plant_args) {
        Ok(plant) => Ok(ProcessSet {
            plant,
            controller,
            recorder,
        }),
        Err(e) => {
            let _ = controller.stop(STOP_GRACE);
            let _ = recorder.stop(RECORDER_GRACE);
            Err(e)
        }
    }
}

fn launch_with(
    options: &LaunchOptions,
    run_id: &RunId,
    config_path: &Path,
) -> Result<RunOutcome, LaunchError> {
    let common = [
        "--config".to_owned(),
        config_path.display().to_string(),
        "--run-id".to_owned(),
        run_id.to_string(),
    ];
    let mut set = start_set(options, &common)?;
    let start = Instant::now();
    let pids = [set.plant.pid(), set.controller.pid(), set.recorder.pid()];
    let (failure, interrupted, stop_ms) = set.supervise()?;
    let wall_s = start.elapsed().as_secs_f64();
    let other_failures = [&set.plant, &set.controller, &set.recorder]
        .into_iter()
        .filter_map(|p| p.failure(false))
        .filter(|f| {
            failure
                .as_ref()
                .is_none_or(|first| first.process != f.process)
        })
        .collect();
    let plant_report = set
        .plant
        .report_line()
        .and_then(|l| serde_json::from_str::<PlantReport>(&l).ok());
    let summary = set
        .recorder
        .report_line()
        .and_then(|l| serde_json::from_str::<RecorderSummary>(&l).ok());
    let recording_bytes = options
        .recording
        .as_ref()
        .and_then(|p| std::fs::metadata(p).ok())
        .map(|m| m.len());
    Ok(RunOutcome {
        run_id: run_id.clone(),
        summary,
        plant: plant_report,
        recording: options.recording.clone(),
        recording_bytes,
        failure,
        other_failures,
        interrupted,
        stop_ms,
        wall_s,
        pids,
    })
}

/// The three processes of a run.
struct ProcessSet {
    plant: Proc,
    controller: Proc,
    recorder: Proc,
}

impl ProcessSet {
    /// Supervises the set until all have exited. Returns the first abnormal end, whether a
    /// stop signal ended the run, and the stop time after a failure in ms.
    fn supervise(&mut self) -> Result<(Option<ProcessFailure>, bool, Option<f64>), LaunchError> {
        loop {
            if STOP_REQUESTED.load(Ordering::SeqCst) {
                self.plant.stop(STOP_GRACE)?;
                self.controller.stop(STOP_GRACE)?;
                self.recorder.stop(RECORDER_GRACE)?;
                return Ok((None, true, None));
            }
            self.plant.poll()?;
            self.controller.poll()?;
            self.recorder.poll()?;
            let plant_running = self.plant.status.is_none();
            // Abnormal: the plant failing, or the controller or the recorder ending while
            // the plant runs. A process killed by a signal is named first.
            let failures = [
                self.controller.failure(plant_running),
                self.recorder.failure(plant_running),
                self.plant.failure(false),
            ];
            let first = failures
                .iter()
                .flatten()
                .find(|f| f.status.starts_with("killed"))
                .or_else(|| failures.iter().flatten().next())
                .cloned();
            if let Some(failure) = first {
                let detected = Instant::now();
                if failure.process == Role::Controller.name() {
                    self.plant.await_exit(SAFE_STATE_GRACE)?;
                }
                self.plant.stop(FAILURE_GRACE)?;
                self.controller.stop(FAILURE_GRACE)?;
                let stop_ms = detected.elapsed().as_secs_f64() * 1e3;
                self.recorder.stop(RECORDER_GRACE)?;
                return Ok((Some(failure), false, Some(stop_ms)));
            }
            if !plant_running {
                // The plant finished the run.
                self.controller.stop(STOP_GRACE * 20)?;
                self.recorder.stop(RECORDER_GRACE)?;
                return Ok((None, false, None));
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }
}

/// The directory of the running executable (where `cargo` puts the sibling binaries).
pub fn sibling_bin_dir() -> std::io::Result<PathBuf> {
    let exe = std::env::current_exe()?;
    Ok(exe.parent().map(Path::to_path_buf).unwrap_or_default())
}
