//! The launcher of `rsm-hil run`: starts the processes of a run ([`process_specs`]: the
//! recorder, the controller and the plant, or in its place a bridge and, for a local chain,
//! an `io-endpoint`) as separate OS processes (the sibling binaries of the running
//! executable) on one run id and one resolved configuration file, waits until each is
//! ready, supervises them, stops them and collects their reports. The list of processes is
//! data; supervision only knows their kinds ([`ProcessKind`]). With
//! [`LaunchOptions::live`] the `live` process ([`crate::hil::live`]) follows the recorder: a
//! [`ProcessKind::Viewer`], whose end never ends the run. With [`launch_observed`] the
//! recorder reports the run so far on its stdout, for the terminal status line.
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
use crate::hil::live::LIVE_NAME;
use crate::hil::plant::PlantReport;
use crate::hil::recorder::{PROGRESS_PREFIX, RecorderSummary, RunProgress};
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
/// How long the launcher reads an exited child's stdout for its report line at most.
pub const REPORT_LINE_TIMEOUT: Duration = Duration::from_secs(5);
/// How long the plant gets to reach its safe state on its own after the controller died.
pub const SAFE_STATE_GRACE: Duration = Duration::from_millis(40);
/// How long a local `io-endpoint` gets to reach its safe state on its own after the bridge
/// failed (its watchdog: `max_consecutive_misses` periods, or the bridge's BYE).
pub const ENDPOINT_SAFE_STATE_GRACE: Duration = Duration::from_millis(100);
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
    /// What stands on the plant side of the set.
    pub plant_side: PlantSide,
    /// The live view (`rsm-hil run --live`): none without it.
    pub live: Option<LiveOptions>,
}

/// The optional `live` process.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LiveOptions {
    /// ADDR:PORT to listen on.
    pub address: String,
    /// Send every N-th sample.
    pub decimate: u64,
    /// Start the run only once a viewer subscribes (the launcher waits for it, without a
    /// time limit, until a stop signal).
    pub wait_for_viewer: bool,
}

/// How often the recorder reports the run so far when the launcher shows progress.
pub const PROGRESS_INTERVAL: Duration = Duration::from_millis(200);
/// How long the live process gets between SIGTERM and SIGKILL.
pub const LIVE_GRACE: Duration = Duration::from_secs(3);

/// What stands on the plant side of a run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PlantSide {
    /// The `plant` process: the emulator on iceoryx2, the run's clock.
    Emulator,
    /// The `bridge` process to an I/O board (or an `io-endpoint`) over UDP at `endpoint`
    /// (`HOST:PORT`); with `None` the launcher starts a local `rsm-hil io-endpoint` on a free
    /// loopback port first.
    Bridge {
        /// The board's address, or none for a local `io-endpoint`.
        endpoint: Option<String>,
    },
}

/// What a process of the set is to the run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ProcessKind {
    /// The process whose end ends the run (the plant, or the bridge).
    Clock,
    /// A process that must live while the clock runs (the controller, a local endpoint):
    /// its end before the clock's is a failure.
    Peer,
    /// The recorder: stopped last, given time to finish its file.
    Sink,
    /// An optional viewer (the live view): its end, normal or not, never ends the run; it
    /// is stopped with the sink.
    Viewer,
}

/// An argument of a process, resolved when the process is started.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Arg {
    /// A literal argument.
    Text(String),
    /// The pid of the process of that name started before this one.
    PidOf(&'static str),
}

/// One process of the set: what to start, when it is ready, how to stop it.
#[derive(Debug, Clone)]
pub struct ProcessSpec {
    /// Its name in messages (`plant`, `controller`, `recorder`, `bridge`, `io-endpoint`).
    pub name: &'static str,
    /// The executable.
    pub program: PathBuf,
    /// Its arguments.
    pub args: Vec<Arg>,
    /// What it is to the run.
    pub kind: ProcessKind,
    /// Between SIGTERM and SIGKILL in an orderly stop.
    pub stop_grace: Duration,
    /// Whether the launcher waits for its `ready` line before it starts the next process
    /// (the clock's `ready` is not waited for: its loop starts once its peers connect).
    pub await_ready: bool,
    /// How long its `ready` line may take ([`READY_TIMEOUT`]); `None`: as long as it takes,
    /// until a stop signal (a live view waiting for its viewer).
    pub ready_timeout: Option<Duration>,
    /// Whether a successful exit before the clock's is normal (a local `io-endpoint` ends
    /// when the bridge says BYE, possibly before the bridge itself has exited).
    pub may_end_first: bool,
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
    /// The processes by name and pid, in start order.
    pub pids: Vec<(&'static str, u32)>,
    /// The local `io-endpoint`'s report line (JSON), when one ran.
    pub endpoint_report: Option<String>,
    /// The live process, if it ended unsuccessfully (the run went on without it).
    pub viewer_failure: Option<ProcessFailure>,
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
    /// Another run (or a process started by hand) holds the run id.
    #[error("run id `{run_id}` is in use: {holder}; choose another --run-id or stop it first")]
    RunIdInUse {
        /// The run id.
        run_id: String,
        /// What holds it: a launcher's lock, or the live processes on its services.
        holder: String,
    },
    /// Whether the run id is in use could not be found out.
    #[error("cannot check whether run id `{run_id}` is in use: {reason}")]
    RunIdCheck {
        /// The run id.
        run_id: String,
        /// The reason.
        reason: String,
    },
}

impl LaunchError {
    /// Whether the user's input is the cause (a run id in use): the CLI exits 2.
    pub fn is_bad_input(&self) -> bool {
        matches!(self, LaunchError::RunIdInUse { .. })
    }
}

/// A launcher's exclusive claim of a run id for the duration of the run: an `flock` on
/// `<tmp>/rsm-hil-<run_id>.lock` (mode 0600, holding the launcher's pid), released by the
/// kernel however the launcher ends; the file is removed when the claim is dropped.
#[derive(Debug)]
pub struct RunIdClaim {
    /// Holds the lock; closing it releases the lock.
    _lock: std::fs::File,
    path: PathBuf,
}

impl RunIdClaim {
    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for RunIdClaim {
    fn drop(&mut self) {
        // Removed while still locked; a launcher that opened it meanwhile sees an unlinked
        // file after its lock and opens the path again.
        let _ = std::fs::remove_file(&self.path);
    }
}

/// The lock file of `run_id`'s claim.
pub fn run_id_lock_path(run_id: &RunId) -> PathBuf {
    std::env::temp_dir().join(format!("rsm-hil-{run_id}.lock"))
}

/// Claims `run_id` for a run: refused ([`LaunchError::RunIdInUse`], naming the holder)
/// when another launcher holds its lock, or when live processes are attached to any
/// iceoryx2 service of the run (processes started by hand, a `replay --republish`, a
/// foreign process). Stale resources of dead processes do not count (iceoryx2 removes them
/// when the run's first node is created).
pub fn claim_run_id(run_id: &RunId) -> Result<RunIdClaim, LaunchError> {
    use std::io::{Read as _, Seek as _, Write as _};
    use std::os::fd::AsRawFd as _;
    use std::os::unix::fs::{MetadataExt as _, OpenOptionsExt as _};
    let path = run_id_lock_path(run_id);
    let check = |reason: String| LaunchError::RunIdCheck {
        run_id: run_id.to_string(),
        reason,
    };
    let mut attempts = 0;
    let mut file = loop {
        attempts += 1;
        let mut file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .mode(0o600)
            .custom_flags(libc::O_NOFOLLOW)
            .open(&path)
            .map_err(|e| check(format!("{}: {e}", path.display())))?;
        // SAFETY: plain system call on a descriptor we own.
        if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
            let e = std::io::Error::last_os_error();
            if e.raw_os_error() != Some(libc::EWOULDBLOCK) {
                return Err(check(format!("lock {}: {e}", path.display())));
            }
            let mut text = String::new();
            let _ = file.read_to_string(&mut text);
            return Err(LaunchError::RunIdInUse {
                run_id: run_id.to_string(),
                holder: format!(
                    "the launcher pid {} (`rsm-hil run`) holds its lock {}",
                    text.trim(),
                    path.display()
                ),
            });
        }
        // The previous holder may have removed the file between our open and our lock.
        let same = match (file.metadata(), std::fs::symlink_metadata(&path)) {
            (Ok(a), Ok(b)) => a.ino() == b.ino() && a.dev() == b.dev(),
            _ => false,
        };
        if same {
            break file;
        }
        if attempts >= 3 {
            return Err(check(format!("{} keeps being replaced", path.display())));
        }
    };
    let pid = std::process::id().to_string();
    file.set_len(0)
        .and_then(|()| file.rewind())
        .and_then(|()| file.write_all(pid.as_bytes()))
        .map_err(|e| check(format!("{}: {e}", path.display())))?;
    let claim = RunIdClaim { _lock: file, path };
    let participants =
        rsm_ipc::services::run_participants(&rsm_ipc::ServiceNames::new(run_id.clone()))
            .map_err(|e| check(e.to_string()))?;
    if !participants.is_empty() {
        let list: Vec<String> = participants.iter().map(ToString::to_string).collect();
        return Err(LaunchError::RunIdInUse {
            run_id: run_id.to_string(),
            holder: format!("its iceoryx2 services are open by {}", list.join(", ")),
        });
    }
    Ok(claim)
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
    name: &'static str,
    kind: ProcessKind,
    stop_grace: Duration,
    may_end_first: bool,
    child: Child,
    lines: Receiver<String>,
    status: Option<ExitStatus>,
    last_line: Option<String>,
}

impl Proc {
    fn spawn(spec: &ProcessSpec, args: &[String]) -> Result<Self, LaunchError> {
        let path = &spec.program;
        let mut child = Command::new(path)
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
            name: spec.name,
            kind: spec.kind,
            stop_grace: spec.stop_grace,
            may_end_first: spec.may_end_first,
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
                process: self.name,
                source,
            })?;
        }
        Ok(self.status)
    }

    fn wait_ready(&mut self, timeout: Option<Duration>) -> Result<(), LaunchError> {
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
                    process: self.name,
                    reason: describe(status),
                });
            }
            if let Some(timeout) = timeout
                && start.elapsed() > timeout
            {
                return Err(LaunchError::NotReady {
                    process: self.name,
                    reason: format!("no `{READY_LINE}` within {} s", timeout.as_secs()),
                });
            }
            if STOP_REQUESTED.load(Ordering::SeqCst) {
                return Err(LaunchError::NotReady {
                    process: self.name,
                    reason: "a stop signal came first".to_owned(),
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
                    process: self.name,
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

    /// The last line the child printed (its JSON report), after it has exited: every line
    /// until its stdout is closed (the reader thread then ends), for at most
    /// [`REPORT_LINE_TIMEOUT`] (a grandchild holding the pipe open). Not an idle timeout: on
    /// a loaded host the reader thread may not run for a while, and a report line missed
    /// here would be a run reported without its figures.
    fn report_line(&mut self) -> Option<String> {
        let deadline = Instant::now() + REPORT_LINE_TIMEOUT;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(line) => {
                    if !line.starts_with(PROGRESS_PREFIX) {
                        self.last_line = Some(line);
                    }
                }
                Err(_) => break,
            }
        }
        self.last_line.take()
    }

    /// Takes the lines printed so far: progress lines go to `on_progress`, the others are
    /// kept as the last line.
    fn take_progress(&mut self, on_progress: &mut dyn FnMut(&RunProgress)) {
        while let Ok(line) = self.lines.try_recv() {
            match line.strip_prefix(PROGRESS_PREFIX) {
                Some(json) => {
                    if let Ok(p) = serde_json::from_str::<RunProgress>(json) {
                        on_progress(&p);
                    }
                }
                None => self.last_line = Some(line),
            }
        }
    }

    /// The child's end as a failure, if it ended unsuccessfully (or at all, with
    /// `any_end`).
    fn failure(&self, any_end: bool) -> Option<ProcessFailure> {
        let status = self.status?;
        (any_end || !status.success()).then(|| ProcessFailure {
            process: self.name,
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

/// Runs the process set as `options` say; returns when every process has exited. Once the
/// set is started, every thread of the calling process keeps off the real-time CPU
/// ([`crate::hil::setup::tool_cpus`]; a warning on stderr if the system refuses).
pub fn launch(options: &LaunchOptions) -> Result<RunOutcome, LaunchError> {
    launch_observed(options, None)
}

/// [`launch`], calling `on_progress` with the recorder's view of the run so far (every
/// [`PROGRESS_INTERVAL`]) while it runs. The recorder prints it on its stdout, which the
/// launcher reads anyway: no real-time process and no subscriber slot is involved.
pub fn launch_observed(
    options: &LaunchOptions,
    on_progress: Option<&mut dyn FnMut(&RunProgress)>,
) -> Result<RunOutcome, LaunchError> {
    catch_stop_signals();
    let run_id = options.run_id.clone().unwrap_or_else(RunId::unique);
    let claim = claim_run_id(&run_id)?;
    let config_path = std::env::temp_dir().join(format!("rsm-hil-{run_id}.toml"));
    let toml = options
        .config
        .to_toml_string()
        .map_err(|e| LaunchError::Config {
            path: config_path.clone(),
            reason: e.to_string(),
        })?;
    write_private(&config_path, &toml).map_err(|e| LaunchError::Config {
        path: config_path.clone(),
        reason: e.to_string(),
    })?;
    let result = launch_with(options, &run_id, &config_path, on_progress);
    // The file is the run's temporary copy; failing to remove it only leaves it behind.
    let _ = std::fs::remove_file(&config_path);
    drop(claim);
    result
}

/// Writes `text` to a new file `path` of mode 0600; a file left there by a launcher that
/// died (the caller holds the run id's claim) is removed first, a symbolic link is
/// removed, never followed.
fn write_private(path: &Path, text: &str) -> std::io::Result<()> {
    use std::io::Write as _;
    use std::os::unix::fs::OpenOptionsExt as _;
    match std::fs::remove_file(path) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(e),
        _ => {}
    }
    std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .open(path)?
        .write_all(text.as_bytes())
}

/// The processes of a run, in start order: a local `io-endpoint` (bridge runs without an
/// endpoint), the recorder, the controller, then the clock (`plant` or `bridge`). `common` are
/// the arguments every process of the set takes (`--config`, `--run-id`).
pub fn process_specs(options: &LaunchOptions, common: &[String]) -> Vec<ProcessSpec> {
    process_specs_with(options, common, false)
}

/// [`process_specs`]; with `progress` the recorder reports the run so far on its stdout.
/// With [`LaunchOptions::live`] the `live` process follows the recorder (a
/// [`ProcessKind::Viewer`], ready before the controller, so it sees sample 0).
pub fn process_specs_with(
    options: &LaunchOptions,
    common: &[String],
    progress: bool,
) -> Vec<ProcessSpec> {
    let text = |v: &[String]| v.iter().cloned().map(Arg::Text).collect::<Vec<_>>();
    let bin = |name: &str| options.bin_dir.join(name);
    let mut specs = Vec::new();
    let endpoint = match &options.plant_side {
        PlantSide::Emulator => None,
        PlantSide::Bridge { endpoint: Some(e) } => Some(e.clone()),
        PlantSide::Bridge { endpoint: None } => {
            let port = free_udp_port().unwrap_or(47_000);
            let address = format!("127.0.0.1:{port}");
            let mut args = vec!["io-endpoint".to_owned()];
            args.extend_from_slice(common);
            args.extend(["--listen".to_owned(), address.clone()]);
            specs.push(ProcessSpec {
                name: ENDPOINT_NAME,
                program: bin("rsm-hil"),
                args: text(&args),
                kind: ProcessKind::Peer,
                stop_grace: STOP_GRACE * 20,
                await_ready: true,
                ready_timeout: Some(READY_TIMEOUT),
                may_end_first: true,
            });
            Some(address)
        }
    };
    let mut recorder_args = common.to_vec();
    match &options.recording {
        Some(path) => recorder_args.extend(["--output".to_owned(), path.display().to_string()]),
        None => recorder_args.push("--no-output".to_owned()),
    }
    if progress {
        recorder_args.extend([
            "--progress-interval-ms".to_owned(),
            PROGRESS_INTERVAL.as_millis().to_string(),
        ]);
    }
    specs.push(ProcessSpec {
        name: Role::Recorder.name(),
        program: bin(Role::Recorder.name()),
        args: text(&recorder_args),
        kind: ProcessKind::Sink,
        stop_grace: RECORDER_GRACE,
        await_ready: true,
        ready_timeout: Some(READY_TIMEOUT),
        may_end_first: false,
    });
    if let Some(live) = &options.live {
        let mut live_args = common.to_vec();
        live_args.extend([
            "--listen".to_owned(),
            live.address.clone(),
            "--decimate".to_owned(),
            live.decimate.to_string(),
        ]);
        if live.wait_for_viewer {
            live_args.push("--wait-for-viewer".to_owned());
        }
        specs.push(ProcessSpec {
            name: LIVE_NAME,
            program: bin(LIVE_NAME),
            args: text(&live_args),
            kind: ProcessKind::Viewer,
            stop_grace: LIVE_GRACE,
            await_ready: true,
            ready_timeout: (!live.wait_for_viewer).then_some(READY_TIMEOUT),
            may_end_first: true,
        });
    }
    specs.push(ProcessSpec {
        name: Role::Controller.name(),
        program: bin(Role::Controller.name()),
        args: text(common),
        kind: ProcessKind::Peer,
        stop_grace: STOP_GRACE * 20,
        await_ready: true,
        ready_timeout: Some(READY_TIMEOUT),
        may_end_first: false,
    });
    let mut clock_args = text(common);
    let clock_name = match endpoint {
        None => Role::Plant.name(),
        Some(address) => {
            clock_args.extend(text(&["--endpoint".to_owned(), address]));
            BRIDGE_NAME
        }
    };
    clock_args.extend([
        Arg::Text("--controller-pid".to_owned()),
        Arg::PidOf(Role::Controller.name()),
        Arg::Text("--expect-subscribers".to_owned()),
        Arg::Text("2".to_owned()),
    ]);
    if let Some(cycles) = options.cycles {
        clock_args.extend(text(&["--cycles".to_owned(), cycles.to_string()]));
    }
    specs.push(ProcessSpec {
        name: clock_name,
        program: bin(clock_name),
        args: clock_args,
        kind: ProcessKind::Clock,
        stop_grace: STOP_GRACE,
        await_ready: false,
        ready_timeout: Some(READY_TIMEOUT),
        may_end_first: false,
    });
    specs
}

/// Name of the bridge process and binary.
pub const BRIDGE_NAME: &str = "bridge";
/// Name of the local I/O endpoint process (`rsm-hil io-endpoint`).
pub const ENDPOINT_NAME: &str = "io-endpoint";

/// A UDP port on 127.0.0.1 that was free a moment ago (the OS's choice of an ephemeral
/// port).
fn free_udp_port() -> Option<u16> {
    let socket = std::net::UdpSocket::bind("127.0.0.1:0").ok()?;
    socket.local_addr().ok().map(|a| a.port())
}

/// Starts the processes of `specs` in order, each after the previous one is ready (where it
/// says so); on a failure the started ones are stopped.
fn start_set(specs: &[ProcessSpec]) -> Result<ProcessSet, LaunchError> {
    let mut started: Vec<Proc> = Vec::with_capacity(specs.len());
    for spec in specs {
        let args: Vec<String> = spec
            .args
            .iter()
            .map(|a| match a {
                Arg::Text(t) => t.clone(),
                Arg::PidOf(name) => started
                    .iter()
                    .find(|p| p.name == *name)
                    .map_or_else(String::new, |p| p.pid().to_string()),
            })
            .collect();
        let result = Proc::spawn(spec, &args).and_then(|mut p| {
            if spec.await_ready
                && let Err(e) = p.wait_ready(spec.ready_timeout)
            {
                let _ = p.stop(STOP_GRACE);
                return Err(e);
            }
            Ok(p)
        });
        match result {
            Ok(p) => started.push(p),
            Err(e) => {
                for p in started.iter_mut().rev() {
                    let _ = p.stop(p.stop_grace);
                }
                return Err(e);
            }
        }
    }
    Ok(ProcessSet { procs: started })
}

/// Pins every thread of the launcher to the tool CPUs ([`crate::hil::setup::tool_cpus`]):
/// from here on it only supervises, and a wake-up of it (the status line, a child's output)
/// on the real-time CPU would preempt the controller. The children keep their own masks.
/// When the other CPUs are busy (a viewer on this machine) the scheduler puts a waking
/// unpinned task on the real-time CPU, where it runs for milliseconds before the controller
/// gets the CPU back (measured with the benchmark's sampling loop and its reading live
/// client unpinned: 140 misses per 100k, against 0-7 with them pinned,
/// `scripts/bench-live.sh`).
fn keep_off_the_real_time_cpu(rt: &rsm_config::RealtimeConfig) {
    let cpus = crate::hil::setup::tool_cpus(rt);
    match rsm_ipc::realtime::pin_process_to_cpus(&cpus) {
        Ok(rsm_ipc::realtime::Setup::Applied) => {}
        Ok(rsm_ipc::realtime::Setup::Degraded(w)) => eprintln!("rsm-hil run: warning: {w}"),
        Err(e) => eprintln!("rsm-hil run: warning: {e}"),
    }
}

fn launch_with(
    options: &LaunchOptions,
    run_id: &RunId,
    config_path: &Path,
    on_progress: Option<&mut dyn FnMut(&RunProgress)>,
) -> Result<RunOutcome, LaunchError> {
    let common = [
        "--config".to_owned(),
        config_path.display().to_string(),
        "--run-id".to_owned(),
        run_id.to_string(),
    ];
    let specs = process_specs_with(options, &common, on_progress.is_some());
    let mut set = start_set(&specs)?;
    keep_off_the_real_time_cpu(&options.config.run.realtime);
    let start = Instant::now();
    let pids = set.procs.iter().map(|p| (p.name, p.pid())).collect();
    let (failure, interrupted, stop_ms) = set.supervise(on_progress)?;
    let wall_s = start.elapsed().as_secs_f64();
    let other_failures = set
        .procs
        .iter()
        .filter(|p| p.kind != ProcessKind::Viewer)
        .filter_map(|p| p.failure(false))
        .filter(|f| {
            failure
                .as_ref()
                .is_none_or(|first| first.process != f.process)
        })
        .collect();
    let mut plant_report = None;
    let mut summary = None;
    let mut endpoint_report = None;
    for p in &mut set.procs {
        let line = p.report_line();
        match p.kind {
            ProcessKind::Clock => {
                plant_report = line.and_then(|l| serde_json::from_str::<PlantReport>(&l).ok());
            }
            ProcessKind::Sink => {
                summary = line.and_then(|l| serde_json::from_str::<RecorderSummary>(&l).ok());
            }
            ProcessKind::Peer if p.name == ENDPOINT_NAME => endpoint_report = line,
            ProcessKind::Peer | ProcessKind::Viewer => {}
        }
    }
    let viewer_failure = set
        .procs
        .iter()
        .filter(|p| p.kind == ProcessKind::Viewer)
        .find_map(|p| p.failure(false));
    // A bridge has no clock of its own: the overruns are the local endpoint's.
    if let (Some(report), Some(line)) = (plant_report.as_mut(), endpoint_report.as_deref())
        && let Ok(endpoint) = serde_json::from_str::<crate::hil::endpoint::EndpointReport>(line)
    {
        report.overruns = endpoint.plant.overruns;
    }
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
        endpoint_report,
        viewer_failure,
    })
}

/// The processes of a run, in start order.
struct ProcessSet {
    procs: Vec<Proc>,
}

impl ProcessSet {
    fn clock(&self) -> Option<&Proc> {
        self.procs.iter().find(|p| p.kind == ProcessKind::Clock)
    }

    /// Stops the processes of `kinds`, in that order of kinds, each with `grace` (or its own
    /// stop grace with `None`).
    fn stop_kinds(
        &mut self,
        kinds: &[ProcessKind],
        grace: Option<Duration>,
    ) -> Result<(), LaunchError> {
        for kind in kinds {
            for p in self.procs.iter_mut().rev().filter(|p| p.kind == *kind) {
                let g = grace.unwrap_or(p.stop_grace);
                p.stop(g)?;
            }
        }
        Ok(())
    }

    /// Supervises the set until all have exited. Returns the first abnormal end, whether a
    /// stop signal ended the run, and the stop time after a failure in ms.
    fn supervise(
        &mut self,
        mut on_progress: Option<&mut dyn FnMut(&RunProgress)>,
    ) -> Result<(Option<ProcessFailure>, bool, Option<f64>), LaunchError> {
        use ProcessKind::{Clock, Peer, Sink, Viewer};
        loop {
            if STOP_REQUESTED.load(Ordering::SeqCst) {
                self.stop_kinds(&[Clock, Peer], Some(STOP_GRACE))?;
                self.stop_kinds(&[Sink, Viewer], None)?;
                return Ok((None, true, None));
            }
            for p in &mut self.procs {
                p.poll()?;
            }
            if let Some(report) = on_progress.as_mut() {
                for p in self.procs.iter_mut().filter(|p| p.kind == Sink) {
                    p.take_progress(&mut **report);
                }
            }
            let clock_running = self.clock().is_some_and(|p| p.status.is_none());
            // Abnormal: the clock failing, or another process ending while the clock runs.
            // A process killed by a signal is named first.
            let failures: Vec<ProcessFailure> = self
                .procs
                .iter()
                .filter_map(|p| match p.kind {
                    Clock => p.failure(false),
                    Peer | Sink => p.failure(clock_running && !p.may_end_first),
                    Viewer => None,
                })
                .collect();
            let first = failures
                .iter()
                .find(|f| f.status.starts_with("killed"))
                .or_else(|| failures.first())
                .cloned();
            if let Some(failure) = first {
                let detected = Instant::now();
                if failure.process == Role::Controller.name()
                    && let Some(clock) = self.procs.iter_mut().find(|p| p.kind == Clock)
                {
                    clock.await_exit(SAFE_STATE_GRACE)?;
                }
                // A local board stand-in owns its safe state, as a board would: it gets
                // the time to reach it once the bridge is gone.
                if failure.process != ENDPOINT_NAME {
                    for p in self.procs.iter_mut().filter(|p| p.name == ENDPOINT_NAME) {
                        p.await_exit(ENDPOINT_SAFE_STATE_GRACE)?;
                    }
                }
                self.stop_kinds(&[Clock, Peer], Some(FAILURE_GRACE))?;
                let stop_ms = detected.elapsed().as_secs_f64() * 1e3;
                self.stop_kinds(&[Sink, Viewer], None)?;
                return Ok((Some(failure), false, Some(stop_ms)));
            }
            if !clock_running {
                // The clock finished the run.
                self.stop_kinds(&[Peer, Sink, Viewer], None)?;
                // A sink that ends unsuccessfully (its recording failed) fails the run.
                let sink_failure = self
                    .procs
                    .iter()
                    .filter(|p| p.kind == Sink)
                    .find_map(|p| p.failure(false));
                return Ok((sink_failure, false, None));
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A child's report line is read until its stdout closes, not until the first pause: a
    /// child (or, on a loaded host, the reader thread) silent for longer than a short idle
    /// timeout still has its report taken (a report missed here was a run reported with an
    /// empty summary: `safe_state` false after a safe state).
    #[test]
    fn the_report_line_is_read_until_the_child_closes_its_stdout() {
        let spec = ProcessSpec {
            name: "report-test",
            program: PathBuf::from("sh"),
            args: Vec::new(),
            kind: ProcessKind::Sink,
            stop_grace: STOP_GRACE,
            await_ready: false,
            ready_timeout: Some(READY_TIMEOUT),
            may_end_first: false,
        };
        let script = "echo first; sleep 0.6; echo '{\"report\": 1}'";
        let mut proc = Proc::spawn(&spec, &["-c".to_owned(), script.to_owned()]).expect("sh");
        assert_eq!(proc.report_line().as_deref(), Some("{\"report\": 1}"));
        let _ = proc.stop(STOP_GRACE);
    }
}
