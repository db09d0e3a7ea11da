//! Issue 11 point 4: `CycleTiming` is now version 2 (the wire's fields appended), and
//! recordings of the previous version still read, replay and report.
//! `tests/data/v1-lockstep-80-cycles.mcap` was written by the previous version (a lockstep
//! run of 80 cycles, `CycleTiming.v1` with its 11 words): its cycle timings read with the
//! version-1 fields as recorded and the new fields zero, `replay --rerun` re-runs it bit for
//! bit, and `report` summarises its 80 cycles.

mod cli_support;

use std::path::{Path, PathBuf};

use rsm_ipc::{CycleTiming, SampleType};
use rsm_recordings::read_recording;

fn v1_recording() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/v1-lockstep-80-cycles.mcap")
}

#[test]
fn a_version_1_recording_reads_with_the_new_fields_zero() {
    assert_eq!(CycleTiming::TYPE_NAME, "rsm_hil::CycleTiming.v2");
    let bytes = std::fs::read(v1_recording()).expect("fixture");
    let text = String::from_utf8_lossy(&bytes);
    assert!(text.contains("rsm_hil::CycleTiming.v1") && !text.contains("CycleTiming.v2"));
    let recording = read_recording(&v1_recording()).expect("a v1 recording reads");
    assert!(recording.integrity.complete, "{:?}", recording.integrity);
    let timings: Vec<CycleTiming> = recording.samples().collect();
    assert_eq!(timings.len(), 80);
    for (k, t) in timings.iter().enumerate() {
        assert_eq!(t.seq, k as u64);
        // Version-1 fields as recorded: a lockstep cycle with an actuation.
        assert!(t.t_act_rx_ns >= t.t_ctrl_tx_ns && t.t_ctrl_tx_ns >= t.t_ctrl_rx_ns);
        assert!(t.feedback_ns > 0);
        // The appended fields are zero.
        let appended = [
            t.wire_in_ns,
            t.wire_out_ns,
            t.board_status,
            t.frames_lost,
            t.frames_duplicated,
            t.frames_reordered,
            t.frames_bad_crc,
            t.frames_malformed,
            t.frames_wrong_session,
            t.acts_late,
            t.acts_missing,
        ];
        assert_eq!(appended, [0; 11], "cycle {k}");
    }
}

#[test]
fn a_version_1_recording_replays_and_reports() {
    let file = v1_recording();
    let file = file.to_str().expect("utf-8 path");
    let rerun = cli_support::rsm_hil(&["replay", file, "--rerun", "--json"]);
    assert!(
        rerun.status.success(),
        "{}",
        String::from_utf8_lossy(&rerun.stderr)
    );
    let rerun = cli_support::json_of(&rerun).expect("json");
    assert_eq!(rerun["identical"], true, "{rerun}");

    let out = std::env::temp_dir().join(format!("rsm-hil-v1-report-{}", std::process::id()));
    let report = cli_support::rsm_hil(&[
        "report",
        file,
        "--out",
        out.to_str().expect("utf-8"),
        "--json",
    ]);
    assert!(
        report.status.success(),
        "{}",
        String::from_utf8_lossy(&report.stderr)
    );
    let report = cli_support::json_of(&report).expect("json");
    assert_eq!(report["summary"]["cycles"], 80, "{report}");
    assert_eq!(report["summary"]["deadline_misses"], 0, "{report}");
    let _ = std::fs::remove_dir_all(&out);
}
