//! Issue 11, the proof that the wire protocol is implementable outside this code base: the
//! C board stub (`wire/c/board_stub.c`, on nothing but `wire/c/rsm_wire.h` and POSIX
//! sockets) is compiled with the system C compiler and serves the Rust bridge of a real
//! `rsm-hil run --plant bridge` (controller, recorder, bridge) for 300 lockstep periods:
//! the run completes with every period answered, no frame lost or rejected on either side,
//! and the recording holds the stub's measurements and the truth it sends as an emulated
//! board.

mod hil_support;

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};

use rsm_ipc::{Actuation, Measurement, PlantTruth};
use rsm_recordings::read_recording;

const PERIODS: u64 = 300;

#[test]
fn the_c_board_stub_serves_the_rust_bridge() {
    let dir = hil_support::scratch_dir("c-board");
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".to_owned());
    let stub = dir.join("board_stub");
    let compiled = Command::new(&cc)
        .args(["-std=c99", "-Wall", "-Wextra", "-Werror", "-O2", "-o"])
        .arg(&stub)
        .arg(root.join("wire/c/board_stub.c"))
        .arg("-I")
        .arg(root.join("wire/c"))
        .output();
    let compiled = match compiled {
        Ok(output) => output,
        Err(e) => {
            // The machine's image has gcc; only a machine without any C compiler skips.
            println!("SKIPPED: no C compiler ({cc:?}: {e}); set CC to run the C board test");
            return;
        }
    };
    assert!(
        compiled.status.success(),
        "the C stub compiles warning-free: {}",
        String::from_utf8_lossy(&compiled.stderr)
    );
    // The stub serves one period more than the run has: MEAS k+1 closes cycle k.
    let mut board = Command::new(&stub)
        .args(["0", &(PERIODS + 1).to_string()])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("the C stub starts");
    let mut lines = BufReader::new(board.stdout.take().expect("stdout")).lines();
    let listening = lines.next().and_then(Result::ok).unwrap_or_default();
    let port: u16 = listening
        .strip_prefix("LISTENING ")
        .and_then(|p| p.trim().parse().ok())
        .unwrap_or_else(|| panic!("LISTENING <port>, got {listening:?}"));
    let record = dir.join("c-board.mcap");
    let duration = format!("{}", PERIODS as f64 * 250e-6);
    let output = hil_support::run(&[
        "--mode",
        "lockstep",
        "--plant",
        "bridge",
        "--endpoint",
        &format!("127.0.0.1:{port}"),
        "--controller",
        "pi",
        "--duration",
        &duration,
        "--record",
        record.to_str().expect("utf-8 path"),
        "--json",
    ]);
    let done = lines
        .map_while(Result::ok)
        .find(|l| l.starts_with("DONE"))
        .unwrap_or_default();
    let _ = board.wait();
    assert!(
        output.status.success(),
        "the run against the C board: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    // The stub counts the periods whose ACT it applied: all 300; MEAS 300 is answered by
    // the bridge's BYE (END_OF_RUN).
    assert!(
        done.starts_with(&format!(
            "DONE periods={PERIODS} misses=0 bad_frames=0 bye=1"
        )),
        "the C board saw every ACT in time, no bad frame, and the BYE: {done}"
    );
    let summary = hil_support::summary(&output);
    assert_eq!(summary["cycles"].as_u64(), Some(PERIODS), "{summary}");
    assert_eq!(summary["deadline_misses"].as_u64(), Some(0), "{summary}");
    let wire = &summary["wire"];
    assert_eq!(wire["acts_sent"].as_u64(), Some(PERIODS), "{wire}");
    for key in [
        "frames_lost",
        "frames_duplicated",
        "frames_reordered",
        "frames_bad_crc",
        "frames_malformed",
        "frames_wrong_session",
        "acts_late",
        "acts_missing",
    ] {
        assert_eq!(wire[key].as_u64(), Some(0), "{key}: {wire}");
    }
    let recording = read_recording(&record).expect("recording");
    let measurements: Vec<Measurement> = recording.samples().collect();
    let actuations: Vec<Actuation> = recording.samples().collect();
    assert_eq!(measurements.len() as u64, PERIODS);
    assert_eq!(actuations.len() as u64, PERIODS);
    // The stub is an emulated board: asked for it (WANT_TRUTH), it sends its RL load's
    // state as the truth, which the bridge publishes (a board without truth publishes none:
    // tests/bridge_faults.rs).
    let truths: Vec<PlantTruth> = recording.samples().collect();
    assert_eq!(truths.len() as u64, PERIODS);
    assert!(
        truths
            .iter()
            .enumerate()
            .all(|(k, t)| t.seq == k as u64 && t.u_dc_v == 48.0)
    );
    // The stub's machine: 48 V DC link, locked rotor.
    assert!(
        measurements
            .iter()
            .all(|m| m.u_dc_v == 48.0 && m.omega_m_rad_s == 0.0)
    );
}
