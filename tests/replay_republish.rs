//! `replay` without `--rerun`: the recorded measurements and setpoints are published on
//! the iceoryx2 services of a run id, standing in for the plant, and what a live
//! controller answers is recorded to a new MCAP file.
//!
//! The live controller is the HIL `controller` binary in
//! [`the_controller_process_answers_the_republished_inputs_as_recorded`], and elsewhere a
//! thread of the test process that does what a controller process does (subscribes to
//! measurements and setpoints, calls feedback, publishes the actuation, prepares, publishes
//! its state), built from the configuration stored in the recording.

mod replay_support;

use std::error::Error;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread;
use std::time::Duration;

use replay_support::{
    config, machine, paper_157_compressed, rsm_hil, simulate_cycles, temp_dir, texts,
    write_recording,
};
use rsm_config::{Config, ControllerKind};
use rsm_controller::{CurrentController, build_controller};
use rsm_hil::replay::fields::ACTUATION_FIELDS;
use rsm_hil::replay::open_recording;
use rsm_hil::replay::republish::{Pacing, RepublishOptions, republish};
use rsm_ipc::{
    Actuation, ControllerState, IpcNode, Measurement, RunId, ServiceNames, Setpoint, SubscriberRole,
};

/// A controller thread on the services of `run_id`; returns the cycles it answered.
fn live_controller(
    run_id: RunId,
    config: Config,
    stop: Arc<AtomicBool>,
) -> thread::JoinHandle<u64> {
    thread::spawn(move || {
        // Built before it connects: the republisher starts once the ports exist.
        let mut controller = build_controller(&config, &machine()).expect("controller");
        let node = IpcNode::new("test-controller", ServiceNames::new(run_id)).expect("node");
        // A deep buffer: a host stall of this thread delays answers but loses no measurement.
        let measurements = node
            .subscriber::<Measurement>(SubscriberRole::Recorder)
            .expect("subscriber");
        let setpoints = node
            .subscriber::<Setpoint>(SubscriberRole::RealTime)
            .expect("subscriber");
        let actuations = node.publisher::<Actuation>().expect("publisher");
        let states = node.publisher::<ControllerState>().expect("publisher");
        let mut setpoint = Setpoint::default();
        let mut answered = 0;
        while !stop.load(Ordering::Acquire) {
            let Some(measurement) = measurements.receive().expect("receive") else {
                thread::sleep(Duration::from_micros(10));
                continue;
            };
            if let Some(latest) = setpoints.receive_latest().expect("receive") {
                setpoint = latest.sample;
            }
            let (actuation, state) = controller.feedback(&measurement, &setpoint);
            actuations.publish(&actuation).expect("publish");
            controller.prepare();
            states.publish(&state).expect("publish");
            answered += 1;
        }
        answered
    })
}

fn recording(dir: &std::path::Path, kind: ControllerKind, cycles: u64) -> std::path::PathBuf {
    let config = config(kind);
    let records = simulate_cycles(&config, paper_157_compressed(&config, 0.005), cycles);
    let path = dir.join("original.mcap");
    write_recording(&path, &config, &records);
    path
}

#[test]
fn a_live_controller_answers_the_republished_inputs_as_recorded() -> Result<(), Box<dyn Error>> {
    const CYCLES: u64 = 60;
    let dir = temp_dir("republish-afap");
    let original = recording(&dir, ControllerKind::Nmpc, CYCLES);
    let answers = dir.join("answers.mcap");
    let run_id = RunId::unique();
    let stop = Arc::new(AtomicBool::new(false));
    let stored = open_recording(&original)?.stored_config()?;
    let controller = live_controller(run_id.clone(), stored, Arc::clone(&stop));

    let output = rsm_hil(&[
        "replay",
        &original.display().to_string(),
        "--as-fast-as-possible",
        "--run-id",
        run_id.as_str(),
        "--record",
        &answers.display().to_string(),
    ]);
    stop.store(true, Ordering::Release);
    let answered = controller
        .join()
        .map_err(|_| "controller thread panicked")?;
    let (stdout, stderr) = texts(&output);
    assert_eq!(output.status.code(), Some(0), "{stderr}");
    assert!(
        stdout.contains(&format!("published:   {CYCLES} measurements")),
        "{stdout}"
    );
    assert!(
        stdout.contains(&format!("answered:    {CYCLES} actuations")),
        "{stdout}"
    );
    assert_eq!(answered, CYCLES);

    // The live controller saw the recorded inputs in lockstep: its answers are the
    // recorded ones, bit for bit (timing fields aside).
    assert_same_actuations(&original, &answers)?;
    let loaded = open_recording(&answers)?;
    assert_eq!(
        loaded.recording.samples::<Measurement>().count() as u64,
        CYCLES
    );
    assert_eq!(
        loaded.recording.samples::<ControllerState>().count() as u64,
        CYCLES
    );

    // The answer recording describes itself: it re-runs identically.
    let output = rsm_hil(&["replay", &answers.display().to_string(), "--rerun"]);
    assert_eq!(output.status.code(), Some(0), "{}", texts(&output).0);
    Ok(())
}

/// The compared actuation fields of `answers` equal those of `original`, cycle by cycle.
fn assert_same_actuations(
    original: &std::path::Path,
    answers: &std::path::Path,
) -> Result<(), Box<dyn Error>> {
    let recorded: Vec<Actuation> = open_recording(original)?.recording.samples().collect();
    let loaded = open_recording(answers)?;
    assert!(loaded.warnings.is_empty(), "{:?}", loaded.warnings);
    let live: Vec<Actuation> = loaded.recording.samples().collect();
    assert_eq!(live.len(), recorded.len());
    for (a, b) in recorded.iter().zip(&live) {
        for field in &ACTUATION_FIELDS {
            assert_eq!(
                (field.get)(a).bits(),
                (field.get)(b).bits(),
                "cycle {}: {}",
                a.seq,
                field.name
            );
        }
    }
    Ok(())
}

#[test]
fn the_controller_process_answers_the_republished_inputs_as_recorded() -> Result<(), Box<dyn Error>>
{
    const CYCLES: u64 = 60;
    let dir = temp_dir("republish-process");
    let original = recording(&dir, ControllerKind::Nmpc, CYCLES);
    let config_path = dir.join("config.toml");
    let stored = open_recording(&original)?
        .recording
        .config_toml
        .unwrap_or_default();
    std::fs::write(&config_path, stored)?;
    let answers = dir.join("answers.mcap");
    let run_id = RunId::unique();
    let mut controller = std::process::Command::new(env!("CARGO_BIN_EXE_controller"))
        .args(["--config", &config_path.display().to_string()])
        .args(["--run-id", run_id.as_str()])
        .stdout(std::process::Stdio::null())
        .spawn()?;
    let output = rsm_hil(&[
        "replay",
        &original.display().to_string(),
        "--as-fast-as-possible",
        "--run-id",
        run_id.as_str(),
        "--record",
        &answers.display().to_string(),
    ]);
    // The controller stops by itself once the stand-in plant is gone; give it 10 s.
    let mut exited = false;
    for _ in 0..1000 {
        if controller.try_wait()?.is_some() {
            exited = true;
            break;
        }
        thread::sleep(Duration::from_millis(10));
    }
    if !exited {
        controller.kill()?;
        controller.wait()?;
    }
    let (stdout, stderr) = texts(&output);
    assert_eq!(output.status.code(), Some(0), "{stderr}");
    assert!(
        stdout.contains(&format!("answered:    {CYCLES} actuations")),
        "{stdout}"
    );
    assert_same_actuations(&original, &answers)?;
    assert!(exited, "the controller did not stop after the republish");
    Ok(())
}

/// One late wake-up of a loaded 2-core host plus the answer to the last measurement, in s.
const LAST_WAKE_UP_AND_ANSWER_S: f64 = 0.010;

#[test]
fn paced_republishing_follows_the_recorded_timing() -> Result<(), Box<dyn Error>> {
    const CYCLES: u64 = 40;
    let dir = temp_dir("republish-paced");
    let original = recording(&dir, ControllerKind::Pi, CYCLES);
    let loaded = open_recording(&original)?;
    let run_id = RunId::unique();
    let stop = Arc::new(AtomicBool::new(false));
    let controller = live_controller(run_id.clone(), loaded.stored_config()?, Arc::clone(&stop));
    let options = RepublishOptions::new(Pacing::Speed(0.5), run_id, None, 10.0)?;
    let summary = republish(&loaded, &options)?;
    stop.store(true, Ordering::Release);
    let answered = controller
        .join()
        .map_err(|_| "controller thread panicked")?;
    assert_eq!(summary.published, CYCLES);
    // The live controller (PI, microseconds per answer) answers every measurement, and the
    // republisher receives every answer: within the 0.5 ms period of this speed, or late
    // (a host stall of the test's controller thread) and counted as such.
    assert_eq!(answered, CYCLES);
    assert_eq!(summary.answered + summary.late, CYCLES, "{summary:?}");
    assert_eq!(summary.unanswered, summary.late);
    eprintln!(
        "{} answers in time, {} late",
        summary.answered, summary.late
    );
    // Absolute wake-ups: the last sample is published at its recorded offset over the
    // speed, (CYCLES - 1) * 250 us / 0.5, no earlier, and late by one wake-up only (a late
    // wake-up does not shift the later samples); then its answer arrives.
    let span_s = (CYCLES - 1) as f64 * 250e-6 / 0.5;
    assert!(
        summary.duration_s >= span_s,
        "{} < {span_s}",
        summary.duration_s
    );
    assert!(
        summary.duration_s <= span_s + LAST_WAKE_UP_AND_ANSWER_S,
        "{} s for a span of {span_s} s",
        summary.duration_s
    );
    assert!(summary.recorded.is_none());
    Ok(())
}

#[test]
fn without_a_controller_republishing_stops_with_a_clear_error() {
    let dir = temp_dir("republish-none");
    let original = recording(&dir, ControllerKind::Pi, 10);
    let output = rsm_hil(&[
        "replay",
        &original.display().to_string(),
        "--run-id",
        "replay-nobody-listens",
        "--timeout-s",
        "0.2",
    ]);
    let (_, stderr) = texts(&output);
    assert_eq!(output.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("no controller connected to run id replay-nobody-listens within 0.2 s"),
        "{stderr}"
    );
}

#[test]
fn bad_pacing_options_are_errors() {
    let dir = temp_dir("republish-options");
    let original = recording(&dir, ControllerKind::Pi, 5);
    for (flag, value) in [("--speed", "0"), ("--speed", "nan"), ("--timeout-s", "0")] {
        let output = rsm_hil(&["replay", &original.display().to_string(), flag, value]);
        let (_, stderr) = texts(&output);
        assert_eq!(output.status.code(), Some(1), "{stderr}");
        assert!(
            stderr.contains(flag) && stderr.contains("must be"),
            "{stderr}"
        );
    }
}
