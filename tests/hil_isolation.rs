//! Issue 15 point 5: no foreign process on a run's channels.
//!
//! - The shared-memory files of a run (iceoryx2's and the project's own) are the user's
//!   alone: no group or other permission bit on any file created during the run, no group
//!   or other write bit on a directory (iceoryx2's directories are 0750 or 0755: they
//!   show file names, never data). The one world-writable iceoryx2 file is the
//!   machine-wide node counter `iox2_*_node.<version>.global_mgmt`, which is not of a run.
//! - A second `Actuation` publisher on a running plant's run puts it in the safe state at
//!   the first cycle it closes after the publisher exists, and the run stops with an error
//!   naming the cause; a plant does not start while one is there.
//! - A run id in use (another launcher's, or live processes on its services) is refused
//!   with exit code 2 naming the run id and its holder.
//! - Two lockstep runs with different run ids in parallel are each bit-identical to
//!   `simulate`.

mod hil_support;

use std::collections::BTreeSet;
use std::os::unix::fs::PermissionsExt as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use rsm_config::Config;
use rsm_hil::simulation::Simulation;
use rsm_ipc::{
    Actuation, ControllerState, CycleTiming, IpcNode, Measurement, PlantTruth, RunId, ServiceNames,
    Setpoint, SubscriberRole, cycle_flags, monotonic_now_ns,
};
use rsm_machine::fem::MachineData;
use rsm_recordings::read_recording;

/// iceoryx2's root directory and the shared-memory directory.
const ICEORYX_ROOT: &str = "/tmp/iceoryx2";
const SHM: &str = "/dev/shm";

/// A run id unique to this test process and `name`.
fn run_id(name: &str) -> String {
    format!("iso-{name}-{}", std::process::id())
}

/// Every path under `dir` (recursively), directories included.
fn tree(dir: &Path, out: &mut BTreeSet<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        let is_dir = entry.file_type().is_ok_and(|t| t.is_dir());
        out.insert(path.clone());
        if is_dir {
            tree(&path, out);
        }
    }
}

/// The iceoryx2 and shared-memory paths that exist now.
fn shared_memory_paths() -> BTreeSet<PathBuf> {
    let mut paths = BTreeSet::new();
    tree(Path::new(ICEORYX_ROOT), &mut paths);
    tree(Path::new(SHM), &mut paths);
    paths
}

/// A long lockstep PI run (60 s of scenario) on `run_id`, recording to `record`, with
/// `extra` arguments; returns once plant, controller and recorder run and the recording
/// has data (the plant's loop runs).
fn start_run(run_id: &str, record: &Path, extra: &[&str]) -> Child {
    let mut args = vec![
        "--mode",
        "lockstep",
        "--controller",
        "pi",
        "--duration",
        "60",
        "--run-id",
        run_id,
        "--record",
        record.to_str().expect("utf-8 path"),
        "--json",
    ];
    args.extend_from_slice(extra);
    let launcher = hil_support::spawn_run(&args);
    let timeout = Duration::from_secs(60);
    let plant_side = if extra.contains(&"bridge") {
        "bridge"
    } else {
        "plant"
    };
    for name in ["recorder", "controller", plant_side] {
        assert!(
            hil_support::wait_for_child(launcher.id(), name, timeout).is_some(),
            "the {name} process starts"
        );
    }
    assert!(
        hil_support::wait_for_file(record, 20_000, timeout),
        "the recording gets data"
    );
    launcher
}

/// Waits up to `timeout` for `child` to exit; kills it (and says so) after that.
fn wait_with_timeout(mut child: Child, timeout: Duration) -> (Output, bool) {
    let start = Instant::now();
    let mut timed_out = false;
    while child.try_wait().expect("try_wait").is_none() {
        if start.elapsed() > timeout {
            hil_support::send_signal(child.id() as i32, libc::SIGINT);
            timed_out = true;
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    (child.wait_with_output().expect("output"), timed_out)
}

/// Mode bits of `path` (without following a symbolic link).
fn mode(path: &Path) -> Option<(u32, bool)> {
    let meta = std::fs::symlink_metadata(path).ok()?;
    Some((meta.permissions().mode() & 0o7777, meta.is_dir()))
}

/// Files created during a run (futex and event wake-ups, so that doorbells and
/// iceoryx2's event sockets exist too) carry no group or other permission bit; the
/// directories no group or other write bit; the launcher's lock and resolved
/// configuration are 0600. The run's own services are among the files checked (their
/// static configurations name the run id).
#[test]
fn the_shared_memory_files_of_a_run_are_its_users_alone() {
    let dir = hil_support::scratch_dir("isolation-modes");
    for (wait, strategy) in [("futex", "\"futex\""), ("event", "\"event\"")] {
        let id = run_id(&format!("modes-{wait}"));
        let before = shared_memory_paths();
        let set = format!("run.wait.lockstep={strategy}");
        let record = dir.join(format!("{wait}.mcap"));
        let launcher = start_run(&id, &record, &["--set", &set]);
        // Everything is read while the run runs: its files go with it.
        let during = shared_memory_paths();
        let lock = std::env::temp_dir().join(format!("rsm-hil-{id}.lock"));
        let config = std::env::temp_dir().join(format!("rsm-hil-{id}.toml"));
        let lock_mode = mode(&lock);
        let config_mode = mode(&config);
        let mut files = 0;
        let mut run_services = 0;
        let mut own = 0;
        let mut sockets = 0;
        for path in during.difference(&before) {
            let name = path.file_name().map(|n| n.to_string_lossy().into_owned());
            let name = name.unwrap_or_default();
            // The machine-wide node counter (iceoryx2 creates it world-writable on
            // purpose, for every user's node ids): not a resource of the run.
            if name.ends_with(".global_mgmt") {
                continue;
            }
            // Gone between the listing and now (another test's run ended): skip.
            let Some((bits, is_dir)) = mode(path) else {
                continue;
            };
            if is_dir {
                assert_eq!(bits & 0o022, 0, "{wait}: directory {path:?} is {bits:o}");
                continue;
            }
            files += 1;
            assert_eq!(
                bits & 0o077,
                0,
                "{wait}: {path:?} is {bits:o}: group or others have access"
            );
            if std::fs::symlink_metadata(path).is_ok_and(|m| {
                use std::os::unix::fs::FileTypeExt as _;
                m.file_type().is_socket()
            }) {
                sockets += 1;
            }
            if name.starts_with(&format!("rsm-hil.{id}.")) {
                own += 1;
            }
            if name.ends_with(".service")
                && std::fs::read(path).is_ok_and(|bytes| {
                    String::from_utf8_lossy(&bytes).contains(&format!("rsm-hil/{id}/"))
                })
            {
                run_services += 1;
            }
        }
        hil_support::send_signal(launcher.id() as i32, libc::SIGINT);
        let (output, _) = wait_with_timeout(launcher, Duration::from_secs(30));
        assert!(
            output.status.success(),
            "{wait}: {}",
            String::from_utf8_lossy(&output.stderr)
        );
        eprintln!(
            "{wait}: {files} files created during the run (of them {run_services} service \
             descriptions of the run, {own} doorbells/progress, {sockets} sockets), all without \
             group or other bits"
        );
        // Six streams, plus the two event services with the event wake-up.
        let services = if wait == "event" { 8 } else { 6 };
        assert!(
            run_services >= services,
            "{wait}: {run_services} service descriptions of the run found"
        );
        // Futex: two doorbells and the recorder's progress; event: the progress.
        let expected_own = if wait == "futex" { 3 } else { 1 };
        assert!(own >= expected_own, "{wait}: {own} doorbell/progress files");
        if wait == "event" {
            assert!(sockets >= 2, "{wait}: {sockets} event sockets");
        }
        assert_eq!(lock_mode, Some((0o600, false)), "{wait}: {lock:?}");
        assert_eq!(config_mode, Some((0o600, false)), "{wait}: {config:?}");
        assert!(!lock.exists() && !config.exists(), "removed after the run");
    }
    // The directories iceoryx2 made: names visible to the group at most, never writable.
    let mut all = BTreeSet::new();
    tree(Path::new(ICEORYX_ROOT), &mut all);
    for path in all.iter().chain([&PathBuf::from(ICEORYX_ROOT)]) {
        if let Some((bits, true)) = mode(path) {
            assert_eq!(bits & 0o022, 0, "directory {path:?} is {bits:o}");
        }
    }
}

/// The test's own node with an `Actuation` publisher on `run_id`: the foreign process.
fn foreign_actuation_publisher(run_id: &str) -> (IpcNode, rsm_ipc::Publisher<Actuation>) {
    let names = ServiceNames::new(RunId::new(run_id).expect("run id"));
    let node = IpcNode::new("intruder", names).expect("node");
    let publisher = node.publisher::<Actuation>().expect("publisher");
    (node, publisher)
}

/// The node of a mid-run intruder on `run_id` and its probe of the run's actuation stream,
/// once the probe sees the run's controller publishing. [`start_run`]'s 20 kB of recording
/// are reached by the file's attachments alone (`config/default.toml` is 14.5 kB), before
/// any cycle: an intruder created then came during the start-up, and twice under load it
/// saw only its own publisher, not the controller's (the premise of a mid-run test broken).
fn intruder_node(run_id: &str) -> (IpcNode, rsm_ipc::Subscriber<Actuation>) {
    let names = ServiceNames::new(RunId::new(run_id).expect("run id"));
    let node = IpcNode::new("intruder", names).expect("node");
    let probe = node
        .subscriber::<Actuation>(SubscriberRole::RealTime)
        .expect("subscriber");
    let start = Instant::now();
    while probe.publisher_count() < 1 {
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "the run's controller does not publish actuations"
        );
        std::thread::sleep(Duration::from_millis(1));
    }
    (node, probe)
}

/// Once the intruder exists mid-run: the actuation publishers its probe sees (the run's
/// controller and itself: 2, as the plant side must see them), their pids, and whether the
/// launcher still runs. Printed and checked, so that a failure says whether the test raced
/// (the run had ended) or the plant side missed a second publisher it could see.
fn intruder_sees_the_run(
    probe: &rsm_ipc::Subscriber<Actuation>,
    launcher: &mut Child,
) -> (usize, bool) {
    let publishers = probe.publisher_count();
    let running = launcher.try_wait().expect("try_wait").is_none();
    eprintln!(
        "the intruder sees {publishers} actuation publishers (pids {:?}, the test is {}); the run \
         is live: {running}",
        probe.publisher_pids(),
        std::process::id()
    );
    (publishers, running)
}

/// A second `Actuation` publisher appearing mid-run: the plant enters the safe state at
/// the latest at the first cycle sampled after the publisher exists (the count is read
/// every cycle), the run fails with the plant's exit code 3 and an error naming the cause
/// and the foreign pid, and the recording shows exactly one `SAFE_STATE` cycle.
#[test]
fn a_second_actuation_publisher_during_a_run_puts_the_plant_in_the_safe_state() {
    let dir = hil_support::scratch_dir("isolation-foreign-running");
    let id = run_id("foreign-running");
    let record = dir.join("run.mcap");
    let mut launcher = start_run(&id, &record, &[]);
    let (node, probe) = intruder_node(&id);
    let t_before_ns = monotonic_now_ns();
    let publisher = node.publisher::<Actuation>().expect("publisher");
    let t_after_ns = monotonic_now_ns();
    let (publishers, running) = intruder_sees_the_run(&probe, &mut launcher);
    let (output, timed_out) = wait_with_timeout(launcher, Duration::from_secs(15));
    drop(publisher);
    drop(probe);
    drop(node);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        !timed_out,
        "the run went on with a second publisher: {stderr}"
    );
    assert!(
        publishers == 2 && running,
        "the run had ended before the intruder existed (a race of the test): {publishers} \
         publishers seen, launcher running {running}; {stderr}"
    );
    assert!(!output.status.success());
    assert!(
        stderr.contains("the plant process") && stderr.contains("exit code 3"),
        "the plant ends the run in the safe state: {stderr}"
    );
    assert!(
        stderr.contains("a second Actuation publisher appeared on the run (2 publishers")
            && stderr.contains(&std::process::id().to_string()),
        "the error names the cause and the foreign pid: {stderr}"
    );
    let summary = hil_support::summary(&output);
    assert_eq!(summary["safe_state"], true, "{summary}");

    let recording = read_recording(&record).expect("recording");
    let timings: Vec<CycleTiming> = recording.samples::<CycleTiming>().collect();
    let safe: Vec<&CycleTiming> = timings
        .iter()
        .filter(|t| t.flags & cycle_flags::SAFE_STATE != 0)
        .collect();
    assert_eq!(safe.len(), 1, "one cycle enters the safe state");
    let safe_seq = safe[0].seq;
    // The first cycle sampled after the publisher surely existed is closed with a check
    // that sees it: the safe state comes at that cycle at the latest (none sampled after
    // it: the cycle in progress saw it). A cycle whose successor was sampled before the
    // publisher was being created closed before it: the safe state comes after those.
    let first_after = timings
        .iter()
        .find(|t| t.t_sample_ns > t_after_ns)
        .map(|t| t.seq);
    let last_before = timings
        .iter()
        .rev()
        .find(|t| t.t_sample_ns < t_before_ns)
        .map_or(0, |t| t.seq);
    eprintln!(
        "safe state at cycle {safe_seq}; last cycle sampled before the publisher's creation \
         {last_before}, first after it {first_after:?} (creation took {:.2} ms)",
        (t_after_ns - t_before_ns) as f64 * 1e-6
    );
    assert!(
        safe_seq <= first_after.unwrap_or(u64::MAX),
        "safe state at cycle {safe_seq}, the publisher existed before cycle {first_after:?}"
    );
    assert!(
        safe_seq >= last_before,
        "safe state at cycle {safe_seq}, before the publisher (cycle {last_before})"
    );
    // Normal cycles until then: every earlier cycle was answered.
    assert!(
        timings
            .iter()
            .filter(|t| t.seq < safe_seq)
            .all(|t| t.flags & cycle_flags::HELD == 0)
    );
}

/// The same through the wire (`--plant bridge`, local io-endpoint): the bridge checks the
/// publisher count every cycle as the plant does; a second publisher ends the session with
/// BYE `ERROR` (detail 2), the board stand-in goes to its safe state, and the bridge stops
/// the run in the safe state naming the cause.
#[test]
fn a_second_actuation_publisher_during_a_bridge_run_stops_it_in_the_safe_state() {
    let dir = hil_support::scratch_dir("isolation-foreign-bridge");
    let id = run_id("foreign-bridge");
    let record = dir.join("run.mcap");
    let mut launcher = start_run(&id, &record, &["--plant", "bridge"]);
    let (node, probe) = intruder_node(&id);
    let t_before_ns = monotonic_now_ns();
    let publisher = node.publisher::<Actuation>().expect("publisher");
    eprintln!(
        "the second publisher exists after {:.2} ms",
        (monotonic_now_ns() - t_before_ns) as f64 * 1e-6
    );
    let (publishers, running) = intruder_sees_the_run(&probe, &mut launcher);
    let (output, timed_out) = wait_with_timeout(launcher, Duration::from_secs(15));
    drop(publisher);
    drop(probe);
    drop(node);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        !timed_out,
        "the run went on with a second publisher: {stderr}"
    );
    assert!(
        publishers == 2 && running,
        "the run had ended before the intruder existed (a race of the test): {publishers} \
         publishers seen, launcher running {running}; {stderr}"
    );
    assert!(
        !output.status.success(),
        "{stderr} STDOUT {}",
        String::from_utf8_lossy(&output.stdout)
    );
    // The bridge tells the board at once (BYE ERROR, detail 2); the board stand-in, in its
    // safe state, exits with the safe-state code and names the host's reason. Whichever of
    // bridge and endpoint the launcher sees end first, the run ends in the safe state and
    // its error output names the cause.
    assert!(
        stderr.contains("exit code 3"),
        "the run ends in the safe state: {stderr}"
    );
    assert!(
        stderr.contains("io-endpoint: safe state from period")
            && stderr.contains(
                "the host ended the session: BYE ERROR 6, detail 2 (a second \
                 Actuation publisher appeared on the host's run"
            ),
        "the board stand-in reports its safe state and the host's reason: {stderr}"
    );
    let recording = read_recording(&record).expect("recording");
    let timings: Vec<CycleTiming> = recording.samples::<CycleTiming>().collect();
    let safe: Vec<&CycleTiming> = timings
        .iter()
        .filter(|t| t.flags & cycle_flags::SAFE_STATE != 0)
        .collect();
    assert_eq!(safe.len(), 1, "one cycle enters the safe state");
    // Lockstep: the bridge stamps measurements with the board's simulated time, so the
    // window is bounded by the cycles recorded, not by the clock: the safe state is the
    // last cycle, and it came within a few milliseconds of the publisher's creation (the
    // run would otherwise go on for 60 s of scenario).
    assert_eq!(Some(safe[0].seq), timings.last().map(|t| t.seq));
}

/// Starts a process binary of the set on `run_id` with `args`, stdout and stderr piped.
fn spawn_process(binary: &str, run_id: &str, args: &[&str]) -> Child {
    Command::new(binary)
        .arg("--config")
        .arg(hil_support::default_config())
        .args(["--run-id", run_id])
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn")
}

/// Reads `child`'s stdout until its `ready` line.
fn await_ready(child: &mut Child) {
    use std::io::BufRead as _;
    let stdout = child.stdout.take().expect("stdout");
    let mut lines = std::io::BufReader::new(stdout).lines();
    assert!(
        lines.any(|l| l.is_ok_and(|l| l == "ready")),
        "the process becomes ready"
    );
    // Keep reading in the background so the child never blocks on a full pipe.
    std::thread::spawn(move || for _ in lines {});
}

/// A plant started while another process publishes actuations on its run refuses to
/// start (exit code 1, naming the run, the publishers' pids and the controller's pid) and
/// publishes no measurement: once with the foreign publisher alone (the controller named
/// by `--controller-pid` has not connected), once beside the real controller.
#[test]
fn a_plant_does_not_start_while_another_actuation_publisher_is_on_its_run() {
    let id = run_id("foreign-before");
    let (node, publisher) = foreign_actuation_publisher(&id);
    let measurements = node
        .subscriber::<Measurement>(SubscriberRole::Recorder)
        .expect("subscriber");
    let me = std::process::id().to_string();

    // The foreign publisher alone; the controller-to-be is a process that never connects.
    let mut stand_in = Command::new("sleep").arg("30").spawn().expect("sleep");
    let stand_in_pid = stand_in.id().to_string();
    let plant = spawn_process(
        env!("CARGO_BIN_EXE_plant"),
        &id,
        &[
            "--expect-subscribers",
            "1",
            "--cycles",
            "400",
            "--controller-pid",
            &stand_in_pid,
        ],
    );
    let (output, timed_out) = wait_with_timeout(plant, Duration::from_secs(20));
    let _ = stand_in.kill();
    let _ = stand_in.wait();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!timed_out, "{stderr}");
    assert_eq!(output.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains(&format!(
            "refusing to start: 1 Actuation publishers on run `{id}` (pids {me}), the controller is pid {stand_in_pid}"
        )),
        "{stderr}"
    );

    // Beside the real controller.
    let mut controller = spawn_process(env!("CARGO_BIN_EXE_controller"), &id, &[]);
    await_ready(&mut controller);
    let controller_pid = controller.id().to_string();
    let plant = spawn_process(
        env!("CARGO_BIN_EXE_plant"),
        &id,
        &[
            "--expect-subscribers",
            "1",
            "--cycles",
            "400",
            "--controller-pid",
            &controller_pid,
        ],
    );
    let (output, timed_out) = wait_with_timeout(plant, Duration::from_secs(20));
    let _ = controller.kill();
    let _ = controller.wait();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!timed_out, "{stderr}");
    assert_eq!(output.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains(&format!(
            "refusing to start: 2 Actuation publishers on run `{id}`"
        )) && stderr.contains(&me)
            && stderr.contains(&controller_pid),
        "{stderr}"
    );
    assert_eq!(
        measurements.receive().expect("receive"),
        None,
        "no measurement was published"
    );
    drop(publisher);
}

/// `rsm-hil run` on a run id in use is refused with exit code 2 naming the run id and its
/// holder: another launcher (by its pid), or live processes on the run's services (by node
/// name and pid). Once the holders are gone the same run id runs.
#[test]
fn a_run_id_in_use_is_refused() {
    let dir = hil_support::scratch_dir("isolation-run-id");
    let id = run_id("in-use");
    let first = start_run(&id, &dir.join("first.mcap"), &[]);
    let second = hil_support::run(&[
        "--mode",
        "lockstep",
        "--controller",
        "pi",
        "--duration",
        "0.01",
        "--run-id",
        &id,
        "--record",
        dir.join("second.mcap").to_str().expect("utf-8"),
    ]);
    let first_pid = first.id();
    hil_support::send_signal(first_pid as i32, libc::SIGINT);
    let (first_output, _) = wait_with_timeout(first, Duration::from_secs(30));
    let stderr = String::from_utf8_lossy(&second.stderr);
    assert_eq!(second.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains(&format!(
            "run id `{id}` is in use: the launcher pid {first_pid} (`rsm-hil run`) holds its lock"
        )),
        "{stderr}"
    );
    assert!(
        !dir.join("second.mcap").exists(),
        "the refused run started nothing"
    );
    assert!(
        first_output.status.success(),
        "the first run is undisturbed: {}",
        String::from_utf8_lossy(&first_output.stderr)
    );

    // A process started by hand on the run's services.
    let other = run_id("in-use-by-hand");
    let names = ServiceNames::new(RunId::new(&other).expect("run id"));
    let node = IpcNode::new("by-hand", names).expect("node");
    let subscriber = node
        .subscriber::<Setpoint>(SubscriberRole::RealTime)
        .expect("subscriber");
    let short = |id: &str| {
        hil_support::run(&[
            "--mode",
            "lockstep",
            "--controller",
            "pi",
            "--duration",
            "0.01",
            "--run-id",
            id,
            "--json",
        ])
    };
    let refused = short(&other);
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert_eq!(refused.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains(&format!(
            "run id `{other}` is in use: its iceoryx2 services are open by node `by-hand` (pid {})",
            std::process::id()
        )),
        "{stderr}"
    );
    drop(subscriber);
    drop(node);

    // Both run ids are free again.
    for id in [&id, &other] {
        let output = short(id);
        assert!(
            output.status.success(),
            "run id {id} after its holder ended: {}",
            String::from_utf8_lossy(&output.stderr)
        );
        assert_eq!(hil_support::summary(&output)["run_id"], id.as_str());
    }
}

/// Cycles of paper-157: nine segments of 0.25 s at 4 kHz.
const CYCLES: usize = 9000;

/// Two lockstep runs of the whole default scenario (NMPC) with different run ids at the
/// same time: their lives overlap, and each run's streams are bit-identical to
/// `simulate` of the configuration stored in its recording.
#[test]
fn two_parallel_runs_are_each_bit_identical_to_simulate() {
    let dir = hil_support::scratch_dir("isolation-parallel");
    let ids = [run_id("parallel-a"), run_id("parallel-b")];
    let records: Vec<PathBuf> = ["a", "b"]
        .iter()
        .map(|n| dir.join(format!("{n}.mcap")))
        .collect();
    let start = Instant::now();
    let children: Vec<Child> = ids
        .iter()
        .zip(&records)
        .map(|(id, record)| {
            hil_support::spawn_run(&[
                "--mode",
                "lockstep",
                "--controller",
                "nmpc",
                "--run-id",
                id,
                "--record",
                record.to_str().expect("utf-8"),
                "--json",
            ])
        })
        .collect();
    // Each launcher's end, polled together.
    let mut children: Vec<(Child, Option<f64>)> = children.into_iter().map(|c| (c, None)).collect();
    while children.iter().any(|(_, end)| end.is_none()) {
        assert!(start.elapsed() < Duration::from_secs(300), "the runs hang");
        for (child, end) in &mut children {
            if end.is_none() && child.try_wait().expect("try_wait").is_some() {
                *end = Some(start.elapsed().as_secs_f64());
            }
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let outputs: Vec<(Output, f64)> = children
        .into_iter()
        .map(|(c, end)| (c.wait_with_output().expect("output"), end.unwrap_or(0.0)))
        .collect();
    let mut plants = Vec::new();
    for ((output, end), id) in outputs.iter().zip(&ids) {
        assert!(
            output.status.success(),
            "run {id}: {}",
            String::from_utf8_lossy(&output.stderr)
        );
        let summary = hil_support::summary(output);
        assert_eq!(summary["run_id"], id.as_str());
        assert_eq!(summary["cycles"].as_u64(), Some(CYCLES as u64), "{summary}");
        assert_eq!(summary["deadline_misses"].as_u64(), Some(0), "{summary}");
        // The plant ran from `wall_s` before the launcher's end to its end (up to the
        // launcher's own stop of the recorder afterwards: an upper bound of the end).
        let wall_s = summary["wall_s"].as_f64().expect("wall_s");
        plants.push((end - wall_s, *end));
    }
    // The runs overlapped: each plant started before the other launcher ended.
    let overlap_s = plants[0].1.min(plants[1].1) - plants[0].0.max(plants[1].0);
    eprintln!("two parallel runs: plants (start, end) {plants:?} s, overlap {overlap_s:.2} s");
    assert!(overlap_s > 0.0, "the runs did not overlap: {plants:?}");

    for record in &records {
        let recording = read_recording(record).expect("recording");
        assert!(recording.integrity.complete, "{:?}", recording.integrity);
        let toml = recording.config_toml.as_deref().expect("config attachment");
        let config = Config::from_toml(toml, &dir.join("recorded.toml")).expect("config");
        let machine = MachineData::load(&config.machine.data_file).expect("machine data");
        let scenario = config.load_scenario().expect("scenario");
        let run = Simulation::new(&config, &machine, scenario)
            .expect("simulation")
            .run()
            .expect("simulate");
        macro_rules! compare {
            ($t:ty, $field:ident) => {{
                let hil = hil_support::stream_bits::<$t, _>(&recording, <$t>::value_bits);
                let sim = hil_support::simulated_bits(&run, |r| r.$field.value_bits());
                assert_eq!(hil.len(), CYCLES, "{} samples", stringify!($t));
                assert_eq!(
                    hil_support::first_difference(&hil, &sim),
                    None,
                    "{} of {record:?} differs from simulate at that cycle",
                    stringify!($t)
                );
            }};
        }
        compare!(Measurement, measurement);
        compare!(Setpoint, setpoint);
        compare!(Actuation, actuation);
        compare!(ControllerState, state);
        compare!(PlantTruth, truth);
    }
}

/// Marker duty of the actuations a start-up intruder publishes (no controller computes it).
const INTRUDER_DUTY: f64 = 0.123_456_789;

/// A second `Actuation` publisher that appears while a bridge run starts, at several
/// instants from the launch on: the run is refused (a run id in use, or the plant side's
/// refusal to start with two publishers) or ends in the safe state, or, if it completes,
/// the intruder never saw the run's controller and none of its actuations (a marker duty,
/// published every millisecond) reached the run's streams (the recording has them all).
/// So however a foreign process comes in during the start-up, it never drives the machine
/// unseen.
#[test]
fn a_second_actuation_publisher_during_the_start_up_never_drives_the_machine_unseen() {
    for (i, delay_ms) in [0_u64, 5, 20, 50, 120, 300].into_iter().enumerate() {
        let dir = hil_support::scratch_dir(&format!("isolation-startup-{i}"));
        let id = run_id(&format!("startup-{i}"));
        let record = dir.join("run.mcap");
        let launcher = hil_support::spawn_run(&[
            "--mode",
            "lockstep",
            "--controller",
            "pi",
            "--duration",
            "20",
            "--run-id",
            &id,
            "--record",
            record.to_str().expect("utf-8 path"),
            "--json",
            "--plant",
            "bridge",
        ]);
        std::thread::sleep(Duration::from_millis(delay_ms));
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let intruder = {
            let stop = std::sync::Arc::clone(&stop);
            let id = id.clone();
            std::thread::spawn(move || {
                let names = ServiceNames::new(RunId::new(&id).expect("run id"));
                let node = IpcNode::new("intruder", names).expect("node");
                let probe = node
                    .subscriber::<Actuation>(SubscriberRole::RealTime)
                    .expect("subscriber");
                let publisher = node.publisher::<Actuation>().expect("publisher");
                let mut most_seen = 0;
                let mut seq = 0;
                while !stop.load(std::sync::atomic::Ordering::Acquire) {
                    most_seen = most_seen.max(probe.publisher_count());
                    let marker = Actuation {
                        seq,
                        duty_abc: [INTRUDER_DUTY; 3],
                        ..Actuation::default()
                    };
                    let _ = publisher.publish(&marker);
                    seq += 1;
                    std::thread::sleep(Duration::from_millis(1));
                }
                most_seen
            })
        };
        let (output, timed_out) = wait_with_timeout(launcher, Duration::from_secs(60));
        stop.store(true, std::sync::atomic::Ordering::Release);
        let most_seen = intruder.join().expect("intruder thread");
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(!timed_out, "delay {delay_ms} ms: the run went on: {stderr}");
        let outcome = if stderr.contains("is in use") {
            "run id in use"
        } else if stderr.contains("refusing to start") {
            "refused to start"
        } else if stderr.contains("a second Actuation publisher appeared") {
            "safe state"
        } else {
            "none of these"
        };
        let refused = outcome != "none of these";
        eprintln!(
            "delay {delay_ms} ms: exit {:?}, {outcome}; the intruder saw at most {most_seen} \
             publishers",
            output.status.code()
        );
        if output.status.success() {
            assert!(
                most_seen < 2,
                "delay {delay_ms} ms: the run completed though the intruder published beside \
                 its controller: {stderr}"
            );
            let recording = read_recording(&record).expect("recording");
            let marked = recording
                .samples::<Actuation>()
                .filter(|a| a.duty_abc[0] == INTRUDER_DUTY)
                .count();
            assert_eq!(
                marked, 0,
                "delay {delay_ms} ms: the intruder's actuations are on the run's stream"
            );
        } else {
            assert!(
                refused,
                "delay {delay_ms} ms: the run failed for another reason: {stderr}"
            );
        }
    }
}
