//! Issue 5 point 7: `kill -9` of the recorder. The launcher stops the plant and the
//! controller within the 100 ms it documents (`hil::launcher`: "the rest must stop within
//! 100 ms") and exits non-zero naming the recorder; the truncated recording is readable up
//! to what reached the disk.

mod hil_support;

use rsm_ipc::Measurement;
use rsm_recordings::read_recording;

#[test]
fn killing_the_recorder_fails_the_run_and_leaves_a_readable_file() {
    let hil_support::LongRun {
        launcher,
        record,
        plant,
        controller,
        recorder,
    } = hil_support::start_long_run("kill-recorder");
    hil_support::send_signal(recorder, libc::SIGKILL);
    let output = launcher.wait_with_output().expect("launcher");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success());
    assert!(
        stderr.contains("the recorder process") && stderr.contains("killed by signal 9"),
        "stderr names the recorder: {stderr}"
    );
    let summary = hil_support::summary(&output);
    let stop_ms = summary["stop_ms"].as_f64().expect("stop_ms");
    assert!(stop_ms < 100.0, "the rest stopped after {stop_ms} ms");
    for (name, pid) in [("plant", plant), ("controller", controller)] {
        assert!(
            !hil_support::process_exists(pid),
            "the {name} (process {pid}) is still there"
        );
    }
    let recording = read_recording(&record).expect("a truncated recording is readable");
    assert!(!recording.integrity.complete);
    let measurements: Vec<Measurement> = recording.samples().collect();
    assert!(!measurements.is_empty(), "what was flushed is there");
    assert!(
        measurements
            .iter()
            .enumerate()
            .all(|(i, m)| m.seq == i as u64)
    );
}
