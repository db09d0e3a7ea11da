//! Shared helpers of the `hil_*` tests: running `rsm-hil run` and the process binaries,
//! finding the child processes, short scenarios, unique scratch directories.

#![allow(dead_code)] // Each test binary uses a part.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

/// The repository's `config/default.toml`.
pub fn default_config() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("config/default.toml")
}

/// A fresh scratch directory for test `name` (unique per process and test).
pub fn scratch_dir(name: &str) -> PathBuf {
    rsm_test_support::scratch_dir(&format!("rsm-hil-test-{name}"))
}

/// Writes a scenario file: `steps` (N m) of `segment_s` each at 157 rad/s.
pub fn write_scenario(dir: &Path, name: &str, segment_s: f64, steps: &[f64]) -> PathBuf {
    let path = dir.join(format!("{name}.toml"));
    let text = format!(
        "description = \"test scenario\"\nspeed_ref_rad_s = 157.0\nsegment_duration_s = {segment_s:?}\n\
         torque_steps_nm = {steps:?}\n"
    );
    std::fs::write(&path, text).expect("scenario file");
    path
}

/// `rsm-hil run` with `args` (the default configuration unless `args` name one).
pub fn run_command(args: &[&str]) -> Command {
    let mut command = Command::new(env!("CARGO_BIN_EXE_rsm-hil"));
    command
        .arg("run")
        .arg("--config")
        .arg(default_config())
        .args(args);
    command
}

/// Runs `rsm-hil run` to its end.
pub fn run(args: &[&str]) -> Output {
    run_command(args).output().expect("rsm-hil run")
}

/// The JSON summary on stdout of a `--json` run.
pub fn summary(output: &Output) -> serde_json::Value {
    let stdout = String::from_utf8_lossy(&output.stdout);
    let line = stdout.lines().last().unwrap_or_default();
    serde_json::from_str(line).unwrap_or_else(|e| {
        panic!(
            "no JSON summary ({e}); stdout:\n{stdout}\nstderr:\n{}",
            String::from_utf8_lossy(&output.stderr)
        )
    })
}

/// Starts `rsm-hil run` with piped stdout and stderr.
pub fn spawn_run(args: &[&str]) -> Child {
    run_command(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn rsm-hil run")
}

/// The pid of the child of `parent` whose command name is `name`, once it exists.
pub fn wait_for_child(parent: u32, name: &str, timeout: Duration) -> Option<i32> {
    let start = Instant::now();
    while start.elapsed() < timeout {
        if let Some(pid) = child_named(parent, name) {
            return Some(pid);
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    None
}

fn child_named(parent: u32, name: &str) -> Option<i32> {
    for entry in std::fs::read_dir("/proc").ok()?.flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<i32>() else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
            continue;
        };
        // pid (comm) state ppid ...
        let Some(close) = stat.rfind(')') else {
            continue;
        };
        let comm = stat
            .get(stat.find('(').map_or(0, |i| i + 1)..close)
            .unwrap_or_default();
        let ppid = stat
            .get(close + 2..)
            .and_then(|rest| rest.split_whitespace().nth(1))
            .and_then(|p| p.parse::<u32>().ok());
        if comm == name && ppid == Some(parent) {
            return Some(pid);
        }
    }
    None
}

/// Whether process `pid` exists (a zombie counts).
pub fn process_exists(pid: i32) -> bool {
    // SAFETY: signal 0 only checks for existence and permission.
    unsafe { libc::kill(pid, 0) == 0 }
}

/// Sends `signal` to `pid`.
pub fn send_signal(pid: i32, signal: i32) {
    // SAFETY: plain system call.
    let rc = unsafe { libc::kill(pid, signal) };
    assert_eq!(rc, 0, "kill({pid}, {signal})");
}

/// Waits until `path` exists and is at least `bytes` long.
pub fn wait_for_file(path: &Path, bytes: u64, timeout: Duration) -> bool {
    let start = Instant::now();
    while start.elapsed() < timeout {
        if std::fs::metadata(path).is_ok_and(|m| m.len() >= bytes) {
            return true;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    false
}

/// A long lockstep run of the PI controller (60 s of scenario), recording to
/// `run.mcap` in a scratch directory, for the tests that stop it from outside.
pub struct LongRun {
    /// The `rsm-hil run` launcher (stdout and stderr piped).
    pub launcher: Child,
    /// The recording.
    pub record: PathBuf,
    /// The three processes of the set.
    pub plant: i32,
    pub controller: i32,
    pub recorder: i32,
}

/// Starts a [`LongRun`] for test `name` and returns once all three processes run and the
/// recording has data on the disk (the recorder flushes every 0.5 s).
pub fn start_long_run(name: &str) -> LongRun {
    let dir = scratch_dir(name);
    let record = dir.join("run.mcap");
    let launcher = spawn_run(&[
        "--mode",
        "lockstep",
        "--controller",
        "pi",
        "--duration",
        "60",
        "--record",
        record.to_str().expect("utf-8 path"),
        "--json",
    ]);
    let start = Duration::from_secs(60);
    let plant = wait_for_child(launcher.id(), "plant", start).expect("the plant process starts");
    let controller =
        wait_for_child(launcher.id(), "controller", start).expect("the controller process runs");
    let recorder =
        wait_for_child(launcher.id(), "recorder", start).expect("the recorder process runs");
    assert!(
        wait_for_file(&record, 20_000, start),
        "the recording gets data"
    );
    LongRun {
        launcher,
        record,
        plant,
        controller,
        recorder,
    }
}

/// The `value_bits` of every sample of stream `T` of `recording`, in recorded order.
pub fn stream_bits<T: rsm_recordings::RecordedSample, const N: usize>(
    recording: &rsm_recordings::Recording,
    bits: impl Fn(&T) -> [u64; N],
) -> Vec<[u64; N]> {
    recording.samples::<T>().map(|s| bits(&s)).collect()
}

/// [`stream_bits`] of the in-process records of `simulate`.
pub fn simulated_bits<const N: usize>(
    run: &rsm_hil::simulation::SimulationRun,
    bits: impl Fn(&rsm_hil::simulation::CycleRecord) -> [u64; N],
) -> Vec<[u64; N]> {
    run.records.iter().map(bits).collect()
}

/// The first cycle where `a` and `b` differ (or where the shorter one ends).
pub fn first_difference<const N: usize>(a: &[[u64; N]], b: &[[u64; N]]) -> Option<usize> {
    a.iter()
        .zip(b)
        .position(|(x, y)| x != y)
        .or((a.len() != b.len()).then(|| a.len().min(b.len())))
}

/// The set-up of an in-process plant or controller loop: `config/default.toml` in `mode`,
/// its machine data and scenario, a fresh run id.
pub fn default_setup(mode: rsm_config::RunMode) -> rsm_hil::hil::setup::ProcessSetup {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut config =
        rsm_config::Config::load(root.join("config/default.toml")).expect("default config");
    config.run.mode = mode;
    let machine = rsm_machine::fem::MachineData::load(root.join(&config.machine.data_file))
        .expect("machine data");
    let scenario = config.load_scenario().expect("scenario");
    rsm_hil::hil::setup::ProcessSetup {
        config,
        machine,
        scenario,
        run_id: rsm_ipc::RunId::unique(),
    }
}
