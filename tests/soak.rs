//! Issue 15 point 1, the CI variant of the soak: `scripts/soak.sh 1` runs the process set in
//! realtime for 60 s (two 30 s runs back to back) and passes only when no process's private
//! memory, descriptors, threads or iceoryx2 files grow after the warm-up, no recorded sample
//! is lost, the run's deadline misses equal those flagged in the recording, and every
//! iceoryx2 file of the runs is gone afterwards (the script's header has the details and the
//! tolerances). This test fails when the script fails, and shows its output.
//!
//! It runs in the normal `cargo test --release` (about 70 s). The 10 minute soak is
//! `scripts/soak.sh` (default 10).

use std::path::Path;
use std::process::Command;

#[test]
fn soak_60_s() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = std::env::temp_dir().join(format!("rsm-hil-soak-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let output = Command::new("bash")
        .arg(root.join("scripts/soak.sh"))
        .arg("1")
        .env("RSM_HIL_BIN", env!("CARGO_BIN_EXE_rsm-hil"))
        .env("SOAK_OUT", &out)
        .output()
        .expect("run bash scripts/soak.sh 1");
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    println!("{stdout}");
    eprintln!("{stderr}");
    assert!(
        output.status.success(),
        "scripts/soak.sh 1 failed ({}); samples in {}:\n{stdout}\n{stderr}",
        output.status,
        out.display()
    );
    assert!(stdout.contains("soak: PASS"), "{stdout}");
    // Two runs were checked against their recordings.
    assert_eq!(stdout.matches("(recording: ").count(), 2, "{stdout}");
    let _ = std::fs::remove_dir_all(&out);
}
