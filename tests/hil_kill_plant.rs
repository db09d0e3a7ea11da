//! Issue 5 point 7: `kill -9` of the plant. Under the launcher: the run fails naming the
//! plant, the controller and the recorder are stopped (the plant and the controller within
//! the 100 ms the launcher documents), the recording is readable up to the failure. On its
//! own: the controller notices that the plant is gone and stops, after the 100 ms silence
//! its detector waits for (`hil::controller::PLANT_SILENCE`) and within one wait slice
//! (10 ms) plus the clean-up of the dead plant's resources and its exit.

mod hil_support;

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use rsm_config::{Config, ControllerKind, RunMode};
use rsm_ipc::{CycleTiming, Measurement, RunId};
use rsm_recordings::read_recording;

/// The controller's silence before it checks whether the plant is gone
/// (`hil::controller::PLANT_SILENCE`).
const PLANT_SILENCE: Duration = Duration::from_millis(100);
/// The slice of its wait between two checks (`hil::controller::WAIT_SLICE_NS`).
const WAIT_SLICE: Duration = Duration::from_millis(10);
/// Removing the dead plant's iceoryx2 resources, the controller's report and its exit.
const CLEANUP_AND_EXIT: Duration = Duration::from_millis(100);

#[test]
fn killing_the_plant_fails_the_run_and_keeps_the_recording() {
    let hil_support::LongRun {
        launcher,
        record,
        plant,
        controller,
        recorder,
    } = hil_support::start_long_run("kill-plant");
    hil_support::send_signal(plant, libc::SIGKILL);
    let output = launcher.wait_with_output().expect("launcher");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success());
    assert!(
        stderr.contains("the plant process") && stderr.contains("killed by signal 9"),
        "stderr names the plant: {stderr}"
    );
    let summary = hil_support::summary(&output);
    let stop_ms = summary["stop_ms"].as_f64().expect("stop_ms");
    assert!(stop_ms < 100.0, "the rest stopped after {stop_ms} ms");
    for pid in [plant, controller, recorder] {
        assert!(
            !hil_support::process_exists(pid),
            "process {pid} is still there"
        );
    }
    let recording = read_recording(&record).expect("the recording is readable");
    assert!(recording.integrity.complete, "{:?}", recording.integrity);
    let measurements: Vec<Measurement> = recording.samples().collect();
    assert!(!measurements.is_empty());
    assert!(
        measurements
            .iter()
            .enumerate()
            .all(|(i, m)| m.seq == i as u64)
    );
    let timings = recording.count(rsm_ipc::Stream::CycleTiming);
    // every cycle up to the failure: the last measurement may be unanswered
    assert!(timings + 1 >= measurements.len() && timings <= measurements.len());
    assert_eq!(summary["cycles"].as_u64(), Some(timings as u64));
    assert!(recording.samples::<CycleTiming>().all(|t| t.flags == 0));
}

#[test]
fn a_controller_on_its_own_stops_when_the_plant_is_killed() {
    let dir = hil_support::scratch_dir("kill-plant-alone");
    let mut config = Config::load(hil_support::default_config()).expect("default config");
    config.run.mode = RunMode::Lockstep;
    config.controller.kind = ControllerKind::Pi;
    let config_path = dir.join("config.toml");
    std::fs::write(&config_path, config.to_toml_string().expect("toml")).expect("config file");
    let run_id = RunId::unique().to_string();
    let common = [
        "--config",
        config_path.to_str().expect("utf-8 path"),
        "--run-id",
        &run_id,
    ];
    let controller = Command::new(env!("CARGO_BIN_EXE_controller"))
        .args(common)
        .stdout(Stdio::piped())
        .spawn()
        .expect("controller");
    let mut plant = Command::new(env!("CARGO_BIN_EXE_plant"))
        .args(common)
        .args(["--expect-subscribers", "1", "--cycles", "10000000"])
        .stdout(Stdio::null())
        .spawn()
        .expect("plant");
    std::thread::sleep(Duration::from_secs(3));
    assert!(
        plant.try_wait().expect("plant status").is_none(),
        "the plant runs"
    );
    let killed = Instant::now();
    plant.kill().expect("kill -9 the plant");
    plant.wait().expect("plant reaped");
    let output = controller.wait_with_output().expect("controller");
    assert!(output.status.success());
    let report: serde_json::Value = serde_json::from_str(
        String::from_utf8_lossy(&output.stdout)
            .lines()
            .last()
            .unwrap_or_default(),
    )
    .expect("controller report");
    assert_eq!(report["stop"], "plant_gone");
    assert!(report["cycles"].as_u64().is_some_and(|n| n > 0));
    // Noticed after the silence, not before (the last measurement came before the kill),
    // and within a wait slice of it plus the clean-up of the dead plant's resources.
    let stopped = killed.elapsed();
    eprintln!("the controller stopped {stopped:?} after the kill");
    assert!(
        stopped >= PLANT_SILENCE,
        "stopped {stopped:?} after the kill"
    );
    assert!(
        stopped <= PLANT_SILENCE + WAIT_SLICE + CLEANUP_AND_EXIT,
        "stopped {stopped:?} after the kill"
    );
}
