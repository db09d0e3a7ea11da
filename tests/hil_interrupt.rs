//! Issue 5 point 7: SIGINT (Ctrl-C) to the launcher stops the run cleanly: exit 0, the
//! summary says interrupted, and the recording is complete and consistent.

mod hil_support;

use rsm_ipc::{Actuation, CycleTiming, Measurement, Stream};
use rsm_recordings::read_recording;

#[test]
fn sigint_stops_the_run_with_a_complete_recording() {
    let hil_support::LongRun {
        launcher, record, ..
    } = hil_support::start_long_run("interrupt");
    hil_support::send_signal(i32::try_from(launcher.id()).expect("pid"), libc::SIGINT);
    let output = launcher.wait_with_output().expect("launcher");
    assert!(
        output.status.success(),
        "a clean stop: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    let summary = hil_support::summary(&output);
    assert_eq!(summary["interrupted"], true);
    assert_eq!(summary["failure"], serde_json::Value::Null);
    let recording = read_recording(&record).expect("recording");
    assert!(recording.integrity.complete, "{:?}", recording.integrity);
    assert_eq!(recording.integrity.messages_lost, Some(0));
    let cycles = recording.count(Stream::CycleTiming);
    assert!(cycles > 0);
    assert_eq!(summary["cycles"].as_u64(), Some(cycles as u64));
    // every closed cycle has its measurement and actuation, in order, no gaps
    let measurements: Vec<Measurement> = recording.samples().collect();
    let actuations: Vec<Actuation> = recording.samples().collect();
    assert!(measurements.len() >= cycles && actuations.len() >= cycles);
    assert!(
        recording
            .samples::<CycleTiming>()
            .enumerate()
            .all(|(i, t)| t.seq == i as u64)
    );
    assert!(recording.integrity.missing_seq.values().all(|&n| n == 0));
    // the overrides reached the processes: the recorded configuration says so
    let config = recording.config_toml.expect("config attachment");
    assert!(config.contains("mode = \"lockstep\""), "{config}");
    assert!(config.contains("kind = \"pi\""), "{config}");
}
