//! Issue 15 point 2: stalls. A realtime run at 4 kHz whose controller or plant is stopped
//! (SIGSTOP) for 20 ms or 500 ms and then resumed (SIGCONT).
//!
//! - **Controller stopped.** Every cycle whose actuation has not come by the next deadline is
//!   a miss (`DEADLINE_MISSED | HELD`), the plant applies the miss policy over the next period
//!   (`run.miss_policy`: the last actuation, or the zero voltage vector) and at exactly the
//!   `run.max_consecutive_misses`-th consecutive miss it enters the safe state (zero voltage
//!   vector, load torque off for 10 ms of simulated time) and the run stops with exit code 3
//!   and an error naming the misses (`src/hil/monitor.rs`, `docs/ARCHITECTURE.md`). A stall
//!   shorter than that is survived: the run recovers at the first answered cycle.
//! - **Plant stopped.** The plant is the clock: the controller keeps waiting (its check for a
//!   gone plant finds the stopped plant's publisher alive), the plant skips the deadlines that
//!   passed (counted as `overruns`, not simulated), the cycle across the stall is answered,
//!   and the run completes.
//! - The recorder stopped in a realtime run is `tests/hil_lossless_lockstep.rs`
//!   (`a_stopped_recorder_never_stalls_a_realtime_run_and_its_losses_are_counted`).
//!
//! The counts come from the configuration (period 1/`run.rate_hz`, `max_consecutive_misses`)
//! and the stop's measured length; the runs are serialised (each uses the shared CPU).

mod hil_support;

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::mpsc::{Receiver, channel};
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

use rsm_config::{Config, MissPolicy, RunMode};
use rsm_ipc::{CycleTiming, PlantTruth, RunId, cycle_flags, monotonic_now_ns};
use rsm_recordings::{Recording, read_recording};

/// One realtime run at a time: each puts plant and controller on the same CPU.
static SERIAL: Mutex<()> = Mutex::new(());

fn serial() -> MutexGuard<'static, ()> {
    SERIAL
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// Scenario length in s: 8000 cycles at 4 kHz; the stop comes after the first flush of the
/// recording (0.5 s), so every stall and its aftermath lie inside the run.
const DURATION_S: f64 = 2.0;
/// How long after `kill(SIGSTOP)` returns the stopped process may still run (delivery on
/// another CPU).
const DELIVERY_NS: u64 = 100_000;
/// How long a resumed process may wait for a CPU after SIGCONT on this kind of shared
/// 2-vCPU VM (other builds running: the plant's own wake-ups come up to a few ms late).
const RESUME_SLACK_NS: u64 = 5_000_000;
/// Simulated time in the safe state before the plant stops (`hil::plant::SAFE_STATE_DURATION_S`).
const SAFE_STATE_DURATION_S: f64 = 0.01;

/// The default configuration, realtime.
fn default_config() -> Config {
    let config = Config::load(hil_support::default_config()).expect("default config");
    assert_eq!(config.run.mode, RunMode::Realtime);
    config
}

fn period_ns(config: &Config) -> u64 {
    (1e9 / config.run.rate_hz).round() as u64
}

/// The instants of a stop: CLOCK_MONOTONIC before SIGSTOP, after SIGSTOP, before SIGCONT.
#[derive(Debug, Clone, Copy)]
struct Stop {
    before_ns: u64,
    after_ns: u64,
    cont_ns: u64,
}

impl Stop {
    /// The longest the process can have been stopped, in ns.
    fn max_len_ns(&self) -> u64 {
        self.cont_ns.saturating_sub(self.before_ns)
    }
}

/// Stops `pid` for `len`, then sends SIGCONT (which may find it gone: the run may have
/// ended in the meantime). `on_stopped` polls while it is stopped.
fn stop_for(pid: i32, len: Duration, mut on_stopped: impl FnMut()) -> Stop {
    let before_ns = monotonic_now_ns();
    hil_support::send_signal(pid, libc::SIGSTOP);
    let after_ns = monotonic_now_ns();
    let end = Instant::now() + len;
    while Instant::now() < end {
        on_stopped();
        std::thread::sleep(Duration::from_micros(500).min(end - Instant::now()));
    }
    let cont_ns = monotonic_now_ns();
    // SAFETY: plain system call; ESRCH (the run already stopped the process) is fine.
    unsafe { libc::kill(pid, libc::SIGCONT) };
    Stop {
        before_ns,
        after_ns,
        cont_ns,
    }
}

/// A scratch directory with the scenario (20 N*m at 157 rad/s for [`DURATION_S`]).
fn scenario(name: &str) -> (PathBuf, PathBuf) {
    let dir = hil_support::scratch_dir(name);
    let scenario = hil_support::write_scenario(&dir, "stall", DURATION_S, &[20.0]);
    (dir, scenario)
}

/// `rsm-hil run` of the default configuration with `set` overrides, stopping process
/// `stopped` (`plant` or `controller`) for `len` once the recording has data.
fn launcher_run(name: &str, set: &[&str], stopped: &str, len: Duration) -> LauncherRun {
    let (dir, scenario) = scenario(name);
    let record = dir.join("run.mcap");
    let duration = DURATION_S.to_string();
    let mut args = vec![
        "--scenario",
        scenario.to_str().expect("utf-8 path"),
        "--duration",
        &duration,
        "--record",
        record.to_str().expect("utf-8 path"),
        "--json",
    ];
    for s in set {
        args.extend(["--set", s]);
    }
    let mut launcher = hil_support::spawn_run(&args);
    let start = Duration::from_secs(60);
    let pid = hil_support::wait_for_child(launcher.id(), stopped, start).expect("the process runs");
    assert!(
        hil_support::wait_for_file(&record, 20_000, start),
        "the recording gets data"
    );
    let mut ended_ns = None;
    let stop = stop_for(pid, len, || {
        if ended_ns.is_none() && launcher.try_wait().ok().flatten().is_some() {
            ended_ns = Some(monotonic_now_ns());
        }
    });
    let output = launcher.wait_with_output().expect("launcher");
    let recording = read_recording(&record).expect("the recording is readable");
    assert!(recording.integrity.complete, "{:?}", recording.integrity);
    LauncherRun {
        summary: hil_support::summary(&output),
        stderr: String::from_utf8_lossy(&output.stderr).into_owned(),
        output,
        recording,
        stop,
        ended_ns,
        pid,
    }
}

struct LauncherRun {
    output: Output,
    summary: serde_json::Value,
    stderr: String,
    recording: Recording,
    stop: Stop,
    /// When the launcher was seen ended while the process was stopped.
    ended_ns: Option<u64>,
    /// The stopped process.
    pid: i32,
}

/// The cycles whose flags have all of `flags`.
fn count_flagged(timings: &[CycleTiming], flags: u64) -> u64 {
    timings.iter().filter(|t| t.flags & flags == flags).count() as u64
}

fn held(t: &CycleTiming) -> bool {
    t.flags & cycle_flags::HELD != 0
}

/// The run of consecutive `HELD` cycles of the stop: the one that contains the first held
/// cycle whose window had not ended when the stop came. Checks that the run begins with
/// the stop: the cycle before it was answered, so it was sampled before the stop took
/// effect. Returns (first seq, length).
fn held_run_of(timings: &[CycleTiming], stop: &Stop, period_ns: u64) -> (u64, u64) {
    let mut first = timings
        .iter()
        .position(|t| held(t) && t.t_sample_ns + period_ns + DELIVERY_NS >= stop.before_ns)
        .expect("a held cycle after the stop");
    while first > 0 && held(&timings[first - 1]) {
        first -= 1;
    }
    let len = timings[first..].iter().take_while(|t| held(t)).count();
    assert!(first > 0, "the run begins with misses");
    let before = &timings[first - 1];
    assert!(
        before.t_sample_ns < stop.after_ns + DELIVERY_NS,
        "held cycles {first}.. ({len}) begin after cycle {} sampled {} us after the stop",
        before.seq,
        before.t_sample_ns.saturating_sub(stop.after_ns) / 1000
    );
    (timings[first].seq, len as u64)
}

/// Every cycle 0..n is in the recording in order, once.
fn assert_contiguous(timings: &[CycleTiming]) {
    assert!(
        timings.iter().enumerate().all(|(i, t)| t.seq == i as u64),
        "cycle timings are not 0..{}",
        timings.len()
    );
}

/// The voltage applied over period `k` (ending at instant k + 1): truth k + 1.
fn applied_over(truths: &[PlantTruth], k: u64) -> [f64; 2] {
    truths
        .iter()
        .find(|t| t.seq == k + 1)
        .unwrap_or_else(|| panic!("no truth {}", k + 1))
        .u_applied_dq_v
}

fn magnitude(u: [f64; 2]) -> f64 {
    u[0].hypot(u[1])
}

/// The miss policy over the periods after the held cycles `first..first + n`: each of them
/// decides the voltage of the next period (eq. 11). Hold keeps the last fresh actuation's
/// stationary-frame vector, so its magnitude in the rotor frame stays that of the period
/// before the first miss (within 1 %: the DC link and the rotation's averaging over 250 us);
/// zero applies exactly [0, 0].
fn assert_policy(truths: &[PlantTruth], policy: MissPolicy, first: u64, n: u64) {
    let fresh = magnitude(applied_over(truths, first));
    assert!(fresh > 1.0, "{fresh} V applied before the first miss");
    let deviation = (first..first + n)
        .map(|c| (magnitude(applied_over(truths, c + 1)) - fresh).abs() / fresh)
        .fold(0.0, f64::max);
    eprintln!(
        "{policy:?}: {fresh:.2} V before the misses, largest relative change {deviation:.2e}"
    );
    for c in first..first + n {
        let u = applied_over(truths, c + 1);
        match policy {
            MissPolicy::Zero => assert_eq!(u, [0.0, 0.0], "period after held cycle {c}"),
            MissPolicy::Hold => assert!(
                (magnitude(u) - fresh).abs() <= 0.01 * fresh,
                "period after held cycle {c}: {u:?} ({} V) against {fresh} V held",
                magnitude(u)
            ),
        }
    }
}

/// A controller stopped longer than `max_consecutive_misses` periods: the safe state at
/// exactly that miss, the miss policy before it, and a run stopped by the plant (exit code
/// 3) with an error naming the misses, while the controller is still stopped.
fn assert_safe_state_at_the_last_allowed_miss(run: &LauncherRun, config: &Config) {
    let period = period_ns(config);
    let max = config.run.max_consecutive_misses;
    let LauncherRun {
        output,
        summary,
        stderr,
        recording,
        stop,
        ..
    } = run;
    assert!(!output.status.success(), "the run must fail: {stderr}");
    eprintln!("{stderr}");
    let timings: Vec<CycleTiming> = recording.samples().collect();
    assert_contiguous(&timings);
    let last = timings.last().expect("cycle timings");
    let s = last.seq;
    // the safe state is the last recorded cycle, and the only one
    assert_ne!(last.flags & cycle_flags::SAFE_STATE, 0, "{last:?}");
    assert_eq!(count_flagged(&timings, cycle_flags::SAFE_STATE), 1);
    // ... at exactly the max-th consecutive miss, which began with the stop
    let (first, len) = held_run_of(&timings, stop, period);
    eprintln!(
        "held run {first}..={s} ({len} cycles), stop at {} ns, first miss sampled at {} ns",
        stop.before_ns, timings[first as usize].t_sample_ns
    );
    assert_eq!(len, max, "consecutive misses up to the safe state");
    assert_eq!(first + max - 1, s);
    let t_first = timings[first as usize].t_sample_ns;
    // a period's deadlines are at least a period apart, and all came before the SIGCONT
    assert!(last.t_sample_ns >= t_first + (max - 1) * period - period / 2);
    assert!(
        last.t_sample_ns < stop.cont_ns,
        "the safe state came while the controller was stopped"
    );
    // the plant's own count and cycle, the recorder's summary and the recording agree
    assert!(
        stderr.contains(&format!(
            "safe state (zero voltage vector, load machine torque off) after cycle {s}: \
             {max} consecutive deadline misses"
        )),
        "the plant names the cause: {stderr}"
    );
    assert!(
        stderr.contains("the plant process") && stderr.contains("exit code 3"),
        "the run's error names the plant's safe-state exit: {stderr}"
    );
    assert_eq!(summary["safe_state"], true);
    assert_eq!(summary["safe_state_seq"].as_u64(), Some(s));
    assert_eq!(
        summary["deadline_misses"].as_u64(),
        Some(count_flagged(&timings, cycle_flags::DEADLINE_MISSED))
    );
    assert_eq!(
        summary["fallback_periods"].as_u64(),
        Some(count_flagged(&timings, cycle_flags::HELD))
    );
    // the miss policy over the periods after the first max - 1 misses; then the safe state:
    // the zero vector for 10 ms of simulated time after the truth at its start (instant s + 1)
    let truths: Vec<PlantTruth> = recording.samples().collect();
    assert_policy(&truths, config.run.miss_policy, first, max - 1);
    let safe: Vec<&PlantTruth> = truths.iter().filter(|t| t.seq > s + 1).collect();
    let safe_periods = (SAFE_STATE_DURATION_S * config.run.rate_hz).round() as usize;
    assert_eq!(safe.len(), safe_periods, "truths in the safe state");
    assert!(safe.iter().all(|t| t.u_applied_dq_v == [0.0, 0.0]));
}

/// Issue 15.2: the controller stopped for 20 ms (80 periods) with the default
/// `max_consecutive_misses = 10` and `miss_policy = "hold"`: nine periods on the held
/// voltage, the safe state at the 10th consecutive miss (2.5 ms after the stop), the run
/// stopped by the plant with exit code 3 naming the 10 misses.
#[test]
fn a_controller_stopped_for_20_ms_reaches_the_safe_state_at_the_10th_miss() {
    let _serial = serial();
    let config = default_config();
    assert_eq!(config.run.max_consecutive_misses, 10);
    assert_eq!(config.run.miss_policy, MissPolicy::Hold);
    let run = launcher_run(
        "stall-controller-20ms",
        &[],
        "controller",
        Duration::from_millis(20),
    );
    assert_safe_state_at_the_last_allowed_miss(&run, &config);
}

/// Issue 15.2: the controller stopped for 500 ms (2000 periods) with
/// `max_consecutive_misses = 200` (50 ms) and `miss_policy = "zero"`: 199 periods on the
/// zero vector, the safe state at the 200th consecutive miss, and the run over, with the
/// plant's error, before the controller is resumed.
#[test]
fn a_controller_stopped_for_500_ms_reaches_the_safe_state_at_the_200th_miss() {
    let _serial = serial();
    let mut config = default_config();
    config.run.max_consecutive_misses = 200;
    config.run.miss_policy = MissPolicy::Zero;
    let run = launcher_run(
        "stall-controller-500ms",
        &["run.max_consecutive_misses=200", "run.miss_policy=\"zero\""],
        "controller",
        Duration::from_millis(500),
    );
    assert_safe_state_at_the_last_allowed_miss(&run, &config);
    let ended = run
        .ended_ns
        .expect("the run ended while the controller was stopped");
    // 50 ms of misses, 10 ms of safe state, the launcher's stop of the rest (< 100 ms)
    let period = period_ns(&config);
    let by = run.stop.after_ns + 200 * period + 40 * period + 100_000_000 + RESUME_SLACK_NS;
    assert!(
        ended <= by,
        "the run ended {} ms after the stop",
        (ended - run.stop.before_ns) as f64 * 1e-6
    );
    assert!(
        !hil_support::process_exists(run.pid),
        "the launcher ended the stopped controller"
    );
}

/// The three processes started by hand on one run id (recorder, controller, plant), so the
/// plant's and the controller's own reports can be read.
struct ProcessSet {
    recorder: Child,
    controller: Child,
    plant: Child,
    record: PathBuf,
    lines: [Receiver<String>; 3],
}

/// The lines of `child`'s stdout, as they come.
fn lines_of(child: &mut Child) -> Receiver<String> {
    let (tx, rx) = channel();
    let stdout = child.stdout.take().expect("piped stdout");
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    rx
}

fn await_ready(lines: &Receiver<String>, name: &str) {
    let line = lines
        .recv_timeout(Duration::from_secs(60))
        .unwrap_or_else(|e| panic!("{name} is not ready: {e}"));
    assert_eq!(line, rsm_hil::hil::READY_LINE, "{name}");
}

fn start_set(name: &str, config: &Config, dir: &Path) -> ProcessSet {
    let config_path = dir.join("config.toml");
    std::fs::write(&config_path, config.to_toml_string().expect("toml")).expect("config");
    let run_id = RunId::unique().to_string();
    let common = [
        "--config",
        config_path.to_str().expect("utf-8 path"),
        "--run-id",
        &run_id,
    ];
    let spawn = |program: &str, extra: &[&str]| {
        Command::new(program)
            .args(common)
            .args(extra)
            .stdout(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("{program}: {e}"))
    };
    let record = dir.join(format!("{name}.mcap"));
    let mut recorder = spawn(
        env!("CARGO_BIN_EXE_recorder"),
        &["--output", record.to_str().expect("utf-8 path")],
    );
    let recorder_lines = lines_of(&mut recorder);
    await_ready(&recorder_lines, "recorder");
    let mut controller = spawn(env!("CARGO_BIN_EXE_controller"), &[]);
    let controller_lines = lines_of(&mut controller);
    await_ready(&controller_lines, "controller");
    let cycles = (DURATION_S * config.run.rate_hz).round() as u64;
    let mut plant = spawn(
        env!("CARGO_BIN_EXE_plant"),
        &[
            "--controller-pid",
            &controller.id().to_string(),
            "--expect-subscribers",
            "2",
            "--cycles",
            &cycles.to_string(),
        ],
    );
    let plant_lines = lines_of(&mut plant);
    await_ready(&plant_lines, "plant");
    ProcessSet {
        recorder,
        controller,
        plant,
        record,
        lines: [recorder_lines, controller_lines, plant_lines],
    }
}

/// The last line of a process's stdout as JSON, after it exited successfully.
fn report(child: &mut Child, lines: &Receiver<String>, name: &str) -> serde_json::Value {
    let status = child.wait().expect("wait");
    assert!(status.success(), "{name}: {status}");
    let last = lines.iter().last().unwrap_or_default();
    serde_json::from_str(&last).unwrap_or_else(|e| panic!("{name} report {last:?}: {e}"))
}

/// Issue 15.2: the controller stopped for 20 ms (80 periods) with
/// `max_consecutive_misses = 200` and `miss_policy = "zero"` is survived: 79 to
/// stop/period + 3 consecutive misses on the zero vector, then fresh actuations again; the
/// plant's deadline monitor counts exactly the recording's flags, the controller counts the
/// measurements it never saw, and the run completes.
#[test]
fn a_controller_stopped_for_20_ms_below_the_limit_is_survived() {
    let _serial = serial();
    let mut config = default_config();
    config.run.max_consecutive_misses = 200;
    config.run.miss_policy = MissPolicy::Zero;
    let (dir, scenario) = scenario("stall-controller-20ms-survived");
    config.run.scenario = scenario.display().to_string();
    let period = period_ns(&config);
    let mut set = start_set("run", &config, &dir);
    // the plant's loop runs once the recording has data (its first flush, 0.5 s)
    assert!(hil_support::wait_for_file(
        &set.record,
        20_000,
        Duration::from_secs(60)
    ));
    let pid = i32::try_from(set.controller.id()).expect("pid");
    let stop = stop_for(pid, Duration::from_millis(20), || {});
    let [recorder_lines, controller_lines, plant_lines] = &set.lines;
    let plant = report(&mut set.plant, plant_lines, "plant");
    let controller = report(&mut set.controller, controller_lines, "controller");
    let recorder = report(&mut set.recorder, recorder_lines, "recorder");
    eprintln!("plant {plant}\ncontroller {controller}");

    let recording = read_recording(&set.record).expect("the recording is readable");
    assert!(recording.integrity.complete, "{:?}", recording.integrity);
    let timings: Vec<CycleTiming> = recording.samples().collect();
    assert_contiguous(&timings);
    let cycles = (DURATION_S * config.run.rate_hz).round() as u64;
    assert_eq!(timings.len() as u64, cycles, "the whole scenario ran");
    assert_eq!(plant["cycles"].as_u64(), Some(cycles));
    assert_eq!(recorder["lost_samples"].as_u64(), Some(0));
    // the stop's misses: every deadline inside the stop but the last, at most every one from
    // a period before it to a period after it
    let (first, len) = held_run_of(&timings, &stop, period);
    let sampled_while_stopped = timings
        .iter()
        .filter(|t| {
            t.t_sample_ns >= stop.after_ns + DELIVERY_NS && t.t_sample_ns + period <= stop.cont_ns
        })
        .map(|t| t.seq)
        .collect::<Vec<_>>();
    eprintln!(
        "held run {first}.. ({len} cycles) for a stop of {} us; {} cycles sampled and due \
         while stopped, plant overruns {}",
        stop.max_len_ns() / 1000,
        sampled_while_stopped.len(),
        plant["overruns"]
    );
    // every cycle sampled and due while the controller was stopped is a miss, and the
    // deadlines the plant served are at most those of the stop (80) and one before and after
    assert!(
        sampled_while_stopped
            .iter()
            .all(|&k| (first..first + len).contains(&k)),
        "cycles {sampled_while_stopped:?} of the stop, held {first}..{}",
        first + len
    );
    assert!(len >= sampled_while_stopped.len() as u64);
    assert!(len <= stop.max_len_ns() / period + 2, "{len} held");
    // recovered: the next cycle is answered, sampled within a period of the resumption
    // (and the host's scheduling latency); no safe state
    let next = &timings[(first + len) as usize];
    assert_eq!(next.flags & cycle_flags::HELD, 0, "{next:?}");
    assert!(
        next.t_sample_ns <= stop.cont_ns + period + RESUME_SLACK_NS,
        "recovered at cycle {} sampled {} us after the SIGCONT",
        next.seq,
        next.t_sample_ns.saturating_sub(stop.cont_ns) / 1000
    );
    assert_eq!(count_flagged(&timings, cycle_flags::SAFE_STATE), 0);
    // the plant's deadline monitor and the recording agree
    assert_eq!(
        plant["deadline_misses"].as_u64(),
        Some(count_flagged(&timings, cycle_flags::DEADLINE_MISSED))
    );
    assert_eq!(
        plant["fallback_periods"].as_u64(),
        Some(count_flagged(&timings, cycle_flags::HELD))
    );
    assert_eq!(recorder["deadline_misses"], plant["deadline_misses"]);
    // the zero vector over the period after each miss, the fresh voltage after the recovery
    let truths: Vec<PlantTruth> = recording.samples().collect();
    assert_policy(&truths, MissPolicy::Zero, first, len);
    assert!(magnitude(applied_over(&truths, first + len + 1)) > 1.0);
    // the controller stopped when the plant was gone; every measurement was answered or
    // counted as skipped: those of the stop but the last (and the one in flight at the stop
    // or read at the SIGCONT may be answered too late), never more than the held cycles
    assert_eq!(controller["stop"], "plant_gone");
    let answered = controller["cycles"].as_u64().expect("cycles");
    let skipped = controller["skipped_measurements"]
        .as_u64()
        .expect("skipped_measurements");
    assert_eq!(answered + skipped, cycles, "{controller}");
    assert!(
        skipped + 2 >= len && skipped <= count_flagged(&timings, cycle_flags::HELD),
        "{skipped} measurements skipped, {len} held in a row"
    );
}

/// A plant stopped for `len` in a launcher run: the run completes, the stall's deadlines
/// are skipped and counted as overruns, and the cycle across the stall is answered.
fn assert_plant_stall_survived(len: Duration) {
    let config = default_config();
    let period = period_ns(&config);
    let cycles = (DURATION_S * config.run.rate_hz).round() as u64;
    let run = launcher_run(
        &format!("stall-plant-{}ms", len.as_millis()),
        &[],
        "plant",
        len,
    );
    let LauncherRun {
        output,
        summary,
        stderr,
        recording,
        stop,
        ended_ns,
        ..
    } = &run;
    // the controller kept waiting: a peer's end before the clock's would fail the run
    assert!(output.status.success(), "the run completes: {stderr}");
    assert!(ended_ns.is_none());
    let timings: Vec<CycleTiming> = recording.samples().collect();
    assert_contiguous(&timings);
    assert_eq!(timings.len() as u64, cycles, "every cycle is simulated");
    assert_eq!(summary["cycles"].as_u64(), Some(cycles));
    assert_eq!(summary["lost_samples"].as_u64(), Some(0));
    assert_eq!(count_flagged(&timings, cycle_flags::SAFE_STATE), 0);
    // the stall: the largest gap between two samples, from the stop to the plant's wake-up
    let (k, gap) = timings
        .windows(2)
        .map(|w| (w[0].seq, w[1].t_sample_ns - w[0].t_sample_ns))
        .max_by_key(|&(_, g)| g)
        .expect("cycles");
    eprintln!(
        "gap after cycle {k}: {} us for a stop of {} us; overruns {}",
        gap / 1000,
        stop.max_len_ns() / 1000,
        summary["overruns"]
    );
    let stopped = len.as_nanos() as u64;
    assert!(
        gap >= stopped && gap <= stop.max_len_ns() + period + RESUME_SLACK_NS,
        "gap {gap} ns for a stop of {} ns",
        stop.max_len_ns()
    );
    let across = &timings[k as usize];
    assert_eq!(
        across.flags & cycle_flags::HELD,
        0,
        "the controller answered the cycle across the stall: {across:?}"
    );
    // the plant's overruns are the deadlines the samples skipped: the stall's gap / period - 1
    // and the host's other late wake-ups (the first and the last sample's wake-up
    // latencies stay below a period)
    let overruns = summary["overruns"].as_u64().expect("overruns");
    let first = timings.first().expect("cycles").t_sample_ns;
    let last = timings.last().expect("cycles").t_sample_ns;
    let skipped = ((last - first) as f64 / period as f64).round() as u64 - (cycles - 1);
    assert!(
        overruns.abs_diff(skipped) <= 1,
        "overruns {overruns}, deadlines skipped by the samples {skipped}"
    );
    assert!(overruns >= stopped / period - 1);
    assert_eq!(
        summary["deadline_misses"].as_u64(),
        Some(count_flagged(&timings, cycle_flags::DEADLINE_MISSED))
    );
}

/// Issue 15.2: the plant stopped for 20 ms (80 periods, less than the controller's 100 ms
/// plant-silence check): the controller keeps waiting and the run completes.
#[test]
fn a_plant_stopped_for_20_ms_resumes_and_the_run_completes() {
    let _serial = serial();
    assert_plant_stall_survived(Duration::from_millis(20));
}

/// Issue 15.2: the plant stopped for 500 ms (longer than the controller's 100 ms
/// plant-silence check): the controller finds the stopped plant's publisher alive, keeps
/// waiting, and the run completes.
#[test]
fn a_plant_stopped_for_500_ms_resumes_and_the_run_completes() {
    let _serial = serial();
    assert_plant_stall_survived(Duration::from_millis(500));
}
