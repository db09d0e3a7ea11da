//! Issue 12 point 2: lossless fast lockstep. A lockstep run at full speed whose recorder is
//! stopped (SIGSTOP) for 1.5 s mid-run: the plant waits for it (`recorder_holds` > 0) and
//! the recording has every sample of every channel, without a gap in `seq`.
//!
//! Without the wait the plant runs on at full speed (about 30 000 cycles/s here, several
//! times the recorder's 8192-sample buffer in 1.5 s) and the recorder loses the oldest
//! samples of every stream.

mod hil_support;

use std::time::Duration;

use rsm_ipc::{Actuation, ControllerState, CycleTiming, Measurement, PlantTruth, Setpoint};
use rsm_recordings::{RecordedSample, Recording, read_recording};

/// The samples of `T` in the recording are seq 0..n without a gap; returns n.
fn contiguous<T: RecordedSample + Copy>(recording: &Recording, seq: impl Fn(&T) -> u64) -> u64 {
    let seqs: Vec<u64> = recording.samples::<T>().map(|s| seq(&s)).collect();
    let first_gap = seqs.iter().enumerate().find(|&(i, &s)| s != i as u64);
    assert!(
        first_gap.is_none(),
        "{}: seq {:?} at index {:?} (of {})",
        std::any::type_name::<T>(),
        first_gap.map(|g| g.1),
        first_gap.map(|g| g.0),
        seqs.len()
    );
    seqs.len() as u64
}

/// Runs `rsm-hil run --mode MODE --controller pi --duration DURATION` with a recording,
/// stops the recorder (SIGSTOP) for `stop` once data is on the disk, resumes it, and
/// returns the run's summary, its output and the recording's path.
fn run_with_a_stopped_recorder(
    name: &str,
    mode: &str,
    duration_s: &str,
    stop: Duration,
) -> (serde_json::Value, std::process::Output, std::path::PathBuf) {
    let dir = hil_support::scratch_dir(name);
    let record = dir.join("run.mcap");
    let launcher = hil_support::spawn_run(&[
        "--mode",
        mode,
        "--controller",
        "pi",
        "--duration",
        duration_s,
        "--record",
        record.to_str().expect("utf-8 path"),
        "--json",
    ]);
    let start = Duration::from_secs(60);
    let recorder =
        hil_support::wait_for_child(launcher.id(), "recorder", start).expect("the recorder runs");
    assert!(
        hil_support::wait_for_file(&record, 20_000, start),
        "the recording gets data"
    );
    hil_support::send_signal(recorder, libc::SIGSTOP);
    std::thread::sleep(stop);
    hil_support::send_signal(recorder, libc::SIGCONT);
    let output = launcher.wait_with_output().expect("launcher");
    (hil_support::summary(&output), output, record)
}

#[test]
fn a_stopped_recorder_holds_a_fast_lockstep_run_and_loses_nothing() {
    let (summary, output, record) = run_with_a_stopped_recorder(
        "lossless-lockstep",
        "lockstep",
        "20",
        Duration::from_millis(1500),
    );
    assert!(
        output.status.success(),
        "run failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    let cycles = summary["cycles"].as_u64().expect("cycles");
    assert_eq!(cycles, 80_000, "20 s at 4 kHz");
    assert_eq!(summary["lost_samples"], 0, "{summary}");
    let holds = summary["recorder_holds"].as_u64().expect("recorder_holds");
    assert!(
        holds > 0,
        "the plant must have waited for the stopped recorder"
    );

    let recording = read_recording(&record).expect("recording");
    assert!(recording.integrity.complete);
    assert_eq!(contiguous::<Measurement>(&recording, |s| s.seq), cycles);
    assert_eq!(contiguous::<Setpoint>(&recording, |s| s.seq), cycles);
    assert_eq!(contiguous::<PlantTruth>(&recording, |s| s.seq), cycles);
    assert_eq!(contiguous::<Actuation>(&recording, |s| s.seq), cycles);
    assert_eq!(contiguous::<ControllerState>(&recording, |s| s.seq), cycles);
    assert_eq!(contiguous::<CycleTiming>(&recording, |s| s.seq), cycles);
}

/// Realtime: a recorder stopped for 3 s (more than its 2 s buffer at 4 kHz) never stalls
/// the loop: the plant's cycles are all there and not late for it, and the samples the
/// recorder could not take are counted (`lost_samples`), never silent.
#[test]
fn a_stopped_recorder_never_stalls_a_realtime_run_and_its_losses_are_counted() {
    let (summary, _output, _record) = run_with_a_stopped_recorder(
        "realtime-recorder-stop",
        "realtime",
        "6",
        Duration::from_secs(3),
    );
    // 3 s at 4 kHz is 12 000 samples per stream against a buffer of 8192: at least the
    // difference is lost in each of the plant's streams.
    let lost = summary["lost_samples"].as_u64().expect("lost_samples");
    assert!(lost >= 3 * (12_000 - 8192), "lost {lost}: {summary}");
    assert_eq!(
        summary["recorder_holds"], 0,
        "realtime never waits for the recorder"
    );
    let loop_s = summary["loop_s"].as_f64().expect("loop_s");
    assert!(
        (5.9..6.5).contains(&loop_s),
        "the plant's loop ran in real time: {loop_s} s"
    );
    let misses = summary["deadline_misses"].as_u64().expect("misses");
    assert!(misses < 240, "{misses} misses of 24 000 cycles (1 %)");
}
