//! Issue 5 point 7: `kill -9` of the controller during a run. The plant goes to the safe
//! state at the first cycle without an actuation (within 2 periods), the launcher stops
//! the rest within 100 ms and exits non-zero naming the controller, the recording is
//! readable up to the failure, and the next run starts without manual cleanup.

mod hil_support;

use rsm_ipc::{Actuation, CycleTiming, Measurement, PlantTruth, cycle_flags};
use rsm_recordings::read_recording;

#[test]
fn killing_the_controller_stops_the_run_in_the_safe_state() {
    let hil_support::LongRun {
        launcher,
        record,
        plant,
        controller,
        ..
    } = hil_support::start_long_run("kill-controller");
    hil_support::send_signal(controller, libc::SIGKILL);
    let output = launcher.wait_with_output().expect("launcher");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success(), "the run must fail");
    assert!(
        stderr.contains("the controller process") && stderr.contains("killed by signal 9"),
        "stderr names the controller: {stderr}"
    );
    assert!(
        stderr.contains("safe state"),
        "the plant reports the safe state: {stderr}"
    );
    let summary = hil_support::summary(&output);
    assert_eq!(summary["safe_state"], true);
    let stop_ms = summary["stop_ms"].as_f64().expect("stop_ms");
    assert!(stop_ms < 100.0, "the rest stopped after {stop_ms} ms");
    assert!(!hil_support::process_exists(plant));
    assert!(!hil_support::process_exists(controller));

    let recording = read_recording(&record).expect("the recording is readable");
    assert!(recording.integrity.complete, "{:?}", recording.integrity);
    let last_actuation = recording
        .samples::<Actuation>()
        .map(|a| a.seq)
        .max()
        .expect("actuations were recorded");
    let timings: Vec<CycleTiming> = recording.samples::<CycleTiming>().collect();
    let safe: Vec<&CycleTiming> = timings
        .iter()
        .filter(|t| t.flags & cycle_flags::SAFE_STATE != 0)
        .collect();
    assert_eq!(safe.len(), 1, "one cycle enters the safe state");
    let safe_seq = safe[0].seq;
    // The cycle after the last answered one has no actuation: safe state over the next
    // period, within 2 periods of the last actuation.
    assert!(
        safe_seq > last_actuation && safe_seq <= last_actuation + 2,
        "safe state at cycle {safe_seq}, last actuation {last_actuation}"
    );
    assert_eq!(summary["safe_state_seq"].as_u64(), Some(safe_seq));
    // every cycle up to the failure is in the file, without gaps
    assert_eq!(timings.len() as u64, safe_seq + 1);
    assert_eq!(
        recording.count(rsm_ipc::Stream::Measurement) as u64,
        safe_seq + 1
    );
    assert!(
        recording
            .samples::<Measurement>()
            .enumerate()
            .all(|(i, m)| m.seq == i as u64)
    );
    assert!(recording.integrity.missing_seq.values().all(|&n| n == 0));
    // The safe state's periods are in the truth stream (after the truth at its start,
    // sequence number safe_seq + 1): the zero voltage vector on the RSM
    // and the load machine's torque off, down to below 1 % of the rated 58 N*m at the stop
    // (10 ms of simulated time: 40 periods at 4 kHz).
    let truths: Vec<PlantTruth> = recording
        .samples::<PlantTruth>()
        .filter(|t| t.seq > safe_seq + 1)
        .collect();
    assert_eq!(truths.len(), 40, "truths after the safe state");
    assert!(truths.iter().all(|t| t.u_applied_dq_v == [0.0, 0.0]));
    let last = truths.last().expect("truths after the safe state");
    assert!(
        last.torque_load_nm.abs() < 0.58,
        "load torque {} N*m at the stop",
        last.torque_load_nm
    );
    assert!(
        stderr.contains("load torque"),
        "the plant reports the load torque: {stderr}"
    );

    // The next run starts without manual cleanup of the killed process's resources.
    let next_record = record.with_file_name("next.mcap");
    let next = hil_support::run(&[
        "--mode",
        "lockstep",
        "--controller",
        "pi",
        "--duration",
        "0.01",
        "--record",
        next_record.to_str().expect("utf-8 path"),
        "--json",
    ]);
    assert!(
        next.status.success(),
        "the next run fails: {}",
        String::from_utf8_lossy(&next.stderr)
    );
    assert_eq!(hil_support::summary(&next)["cycles"].as_u64(), Some(40));
}
