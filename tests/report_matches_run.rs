//! `rsm-hil report` on a HIL recording gives the summary `rsm-hil run` printed for that
//! run: cycles, deadline misses, turnaround percentiles (the same histogram) and the RMS
//! current error (the same pairs; summed in another order, so equal to rounding).

mod hil_support;

use std::error::Error;
use std::process::Command;

#[test]
fn the_report_of_a_run_repeats_its_summary() -> Result<(), Box<dyn Error>> {
    let dir = hil_support::scratch_dir("report-matches-run");
    let record = dir.join("run.mcap");
    let output = hil_support::run(&[
        "--mode",
        "lockstep",
        "--duration",
        "0.3",
        "--record",
        record.to_str().ok_or("utf-8 path")?,
        "--json",
    ]);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let run = hil_support::summary(&output);
    let report_dir = dir.join("report");
    let report = Command::new(env!("CARGO_BIN_EXE_rsm-hil"))
        .arg("report")
        .arg(&record)
        .arg("--out")
        .arg(&report_dir)
        .arg("--json")
        .output()?;
    assert!(
        report.status.success(),
        "{}",
        String::from_utf8_lossy(&report.stderr)
    );
    let json: serde_json::Value = serde_json::from_slice(&report.stdout)?;
    let summary = &json["summary"];
    assert_eq!(summary["cycles"], run["cycles"]);
    assert_eq!(run["cycles"], 1200);
    assert_eq!(summary["deadline_misses"], run["deadline_misses"]);
    for key in ["p50", "p99", "p999", "max"] {
        assert_eq!(
            summary["turnaround_us"][key], run["turnaround_us"][key],
            "turnaround {key}"
        );
    }
    let rms_report = summary["rms_current_error_a"]
        .as_f64()
        .ok_or("report rms")?;
    let rms_run = run["rms_current_error_a"].as_f64().ok_or("run rms")?;
    assert!(
        (rms_report - rms_run).abs() <= 1e-12 * rms_run && rms_run > 0.0,
        "report {rms_report} vs run {rms_run}"
    );
    assert_eq!(summary["current_error_against_true_current"], true);
    Ok(())
}
