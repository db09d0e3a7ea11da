//! Issue 5 point 6: the recording of a HIL run (three processes) validated by an
//! independent reader, the Python `mcap` package with `mcap-ros2-support`
//! (`scripts/validate_mcap.py`): every channel decodes, every channel holds one sample per
//! cycle, no gaps in the sequence numbers, the configuration is inside. Needs the virtual
//! environment of `scripts/setup-python.sh`; without it the test fails and says so.

mod hil_support;

use std::path::Path;
use std::process::Command;

#[test]
fn python_mcap_validates_a_hil_recording() {
    let dir = hil_support::scratch_dir("python");
    let record = dir.join("run.mcap");
    let output = hil_support::run(&[
        "--mode",
        "lockstep",
        "--controller",
        "nmpc",
        "--duration",
        "0.05",
        "--record",
        record.to_str().expect("utf-8 path"),
        "--json",
    ]);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let cycles = hil_support::summary(&output)["cycles"]
        .as_u64()
        .expect("cycles");
    assert_eq!(cycles, 200);
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let python = root.join(".venv/bin/python");
    assert!(
        python.exists(),
        "{} is missing: run scripts/setup-python.sh",
        python.display()
    );
    let validation = Command::new(python)
        .arg(root.join("scripts/validate_mcap.py"))
        .arg(&record)
        .args(["--expect-count", &cycles.to_string(), "--expect-config"])
        .output()
        .expect("validate_mcap.py");
    assert!(
        validation.status.success(),
        "validation failed:\n{}",
        String::from_utf8_lossy(&validation.stderr)
    );
    let report: serde_json::Value =
        serde_json::from_slice(&validation.stdout).expect("JSON report");
    assert_eq!(report["channels"].as_object().map(|c| c.len()), Some(6));
}
