//! Issue 15 point 3: the recording hits a write error mid-run (a full filesystem, a
//! file-size limit) or cannot be created (a read-only target).
//!
//! Mid-run, the error ends the recording, not the run: the plant and the controller run
//! to the end as in a normal run (in lockstep every figure of the summary has the bits of a
//! normal run's; in realtime the loop keeps its period and nothing is lost), the summary is
//! printed all the same, the run exits non-zero with the recorder's message naming the file
//! and the failure, the file reads as a truncated recording up to the failure, and the run
//! leaves no iceoryx2 service behind. A target that cannot be created stops the run before
//! the plant starts.
//!
//! The filesystem cases mount a tmpfs (root only: without the permission they say so on
//! stderr and pass without checking anything); the file-size limit works for any user.

mod hil_support;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::Duration;

use rsm_ipc::{Actuation, ControllerState, CycleTiming, Measurement, PlantTruth, Setpoint};
use rsm_recordings::{RecordedSample, Recording, read_recording};

/// 4 s of the default scenario at 4 kHz: 16 000 cycles, about 6 MB of recording.
const DURATION_S: &str = "4";
const CYCLES: u64 = 16_000;

/// A tmpfs mounted on a scratch directory, unmounted when dropped.
struct Tmpfs(PathBuf);

impl Tmpfs {
    /// Mounts a tmpfs of `options` (e.g. `size=2m`) on a fresh directory for test `name`;
    /// `None` without the permission to mount.
    fn mount(name: &str, options: &str) -> Option<Self> {
        let dir = hil_support::scratch_dir(name).join("mnt");
        std::fs::create_dir_all(&dir).expect("mount point");
        let status = Command::new("mount")
            .args(["-t", "tmpfs", "-o", options, "tmpfs"])
            .arg(&dir)
            .status();
        if status.is_ok_and(|s| s.success()) {
            Some(Self(dir))
        } else {
            eprintln!(
                "skipped: cannot mount a tmpfs on {} (needs root)",
                dir.display()
            );
            None
        }
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

/// `rsm-hil run --controller pi --duration 4 --json` in `mode`, recording to `record`.
fn run_args<'a>(mode: &'a str, record: &'a Path) -> [&'a str; 9] {
    [
        "--mode",
        mode,
        "--controller",
        "pi",
        "--duration",
        DURATION_S,
        "--record",
        record.to_str().expect("utf-8 path"),
        "--json",
    ]
}

fn stderr(output: &Output) -> String {
    String::from_utf8_lossy(&output.stderr).into_owned()
}

/// The size in the recorder's message `recording PATH: write failed after N bytes: REASON`
/// (the message must be there, with this path and reason).
fn failed_after_bytes(stderr: &str, record: &Path, reason: &str) -> u64 {
    let prefix = format!(
        "recorder: error: recording {}: write failed after ",
        record.display()
    );
    let line = stderr
        .lines()
        .find_map(|l| l.strip_prefix(prefix.as_str()))
        .unwrap_or_else(|| panic!("no `{prefix}` on stderr:\n{stderr}"));
    let (bytes, rest) = line.split_once(" bytes: ").expect("`N bytes: reason`");
    assert!(
        rest.starts_with(reason),
        "reason `{rest}`, expected `{reason}`"
    );
    bytes.parse().expect("a byte count")
}

/// The samples of `T` are seq 0..n without a gap; returns n.
fn contiguous<T: RecordedSample>(recording: &Recording, seq: impl Fn(&T) -> u64) -> u64 {
    let seqs: Vec<u64> = recording.samples::<T>().map(|s| seq(&s)).collect();
    let gap = seqs.iter().zip(0..).position(|(&s, i)| s != i);
    assert!(
        gap.is_none(),
        "{}: seq {:?} at index {gap:?}",
        std::any::type_name::<T>(),
        gap.and_then(|i| seqs.get(i))
    );
    seqs.len() as u64
}

/// The samples of `T` have increasing seqs from 0 (the controller's streams in realtime:
/// a measurement the controller skipped for a newer one has no answer); returns how many.
fn increasing<T: RecordedSample>(recording: &Recording, seq: impl Fn(&T) -> u64) -> u64 {
    let seqs: Vec<u64> = recording.samples::<T>().map(|s| seq(&s)).collect();
    let bad = seqs.windows(2).position(|w| w[1] <= w[0]);
    assert!(
        bad.is_none(),
        "{}: seq not increasing at index {bad:?}",
        std::any::type_name::<T>()
    );
    seqs.len() as u64
}

/// The recording reads as truncated, every stream of the plant without a gap from seq 0
/// (and, in lockstep, the controller's too; in realtime with increasing seqs), and it
/// stopped mid-run (some, not all, of the run's measurements).
fn check_truncated_recording(record: &Path, lockstep: bool) {
    let recording = read_recording(record).expect("a recording cut by a failure reads");
    assert!(!recording.integrity.complete);
    assert!(recording.integrity.truncated.is_some());
    let n = contiguous::<Measurement>(&recording, |s| s.seq);
    assert!(
        (1..CYCLES).contains(&n),
        "{n} of {CYCLES} measurements: the failure came mid-run"
    );
    let (actuations, states) = if lockstep {
        (
            contiguous::<Actuation>(&recording, |s| s.seq),
            contiguous::<ControllerState>(&recording, |s| s.seq),
        )
    } else {
        (
            increasing::<Actuation>(&recording, |s| s.seq),
            increasing::<ControllerState>(&recording, |s| s.seq),
        )
    };
    // Every stream stops near the same cycle: within a chunk of it.
    for m in [
        contiguous::<Setpoint>(&recording, |s| s.seq),
        contiguous::<PlantTruth>(&recording, |s| s.seq),
        contiguous::<CycleTiming>(&recording, |s| s.seq),
        actuations,
        states,
    ] {
        assert!(m.abs_diff(n) < 4000, "{m} against {n} measurements");
    }
}

/// Service files of runs whose id starts with `prefix` in iceoryx2's directory.
fn services_left(prefix: &str) -> Vec<PathBuf> {
    let pattern = format!("service_name = \"rsm-hil/{prefix}");
    std::fs::read_dir("/tmp/iceoryx2/services")
        .map(|dir| {
            dir.flatten()
                .map(|e| e.path())
                .filter(|p| std::fs::read_to_string(p).is_ok_and(|t| t.contains(pattern.as_str())))
                .collect()
        })
        .unwrap_or_default()
}

/// The run failed with the recorder's exit code, its summary says why, and its services
/// and the recorder's lockstep progress file are gone.
fn check_failed_run_and_summary(output: &Output, summary: &serde_json::Value) {
    assert_eq!(output.status.code(), Some(1), "{}", stderr(output));
    let failure = summary["failure"].as_str().unwrap_or_default();
    assert!(
        failure.starts_with("recorder (pid ") && failure.ends_with("exit code 4"),
        "failure: {failure}"
    );
    let run_id = summary["run_id"].as_str().expect("run_id");
    let left = services_left(&format!("{run_id}/"));
    assert!(left.is_empty(), "services of run {run_id} left: {left:?}");
    let progress = PathBuf::from(format!("/dev/shm/rsm-hil.{run_id}.recorder.progress"));
    assert!(!progress.exists(), "{} left", progress.display());
}

/// Lockstep onto a 2 MiB tmpfs: the disk fills after about a third of the 6 MB run. The
/// run goes on: its summary has the bits of a normal run's (cycles, misses, fallback
/// periods, lost and unanswered samples, per-stream counts, RMS current error), the run
/// exits non-zero with `recording PATH: write failed after N bytes: No space left on
/// device`, N is the file's size and the tmpfs's, and the file reads up to the failure.
#[test]
fn a_full_filesystem_ends_the_recording_not_the_run() {
    let Some(tmpfs) = Tmpfs::mount("full-disk", "size=2m") else {
        return;
    };
    let record = tmpfs.0.join("run.mcap");
    let reference_record = hil_support::scratch_dir("full-disk-reference").join("run.mcap");
    let reference = hil_support::run(&run_args("lockstep", &reference_record));
    assert!(reference.status.success(), "{}", stderr(&reference));
    let reference = hil_support::summary(&reference);

    let output = hil_support::run(&run_args("lockstep", &record));
    let summary = hil_support::summary(&output);
    let err = stderr(&output);
    let bytes = failed_after_bytes(&err, &record, "No space left on device");
    let size = std::fs::metadata(&record).expect("the recording").len();
    assert_eq!(bytes, size, "nothing written after the failure");
    assert_eq!(size, 2 << 20, "the failure came when the 2 MiB were full");
    check_failed_run_and_summary(&output, &summary);

    assert_eq!(summary["cycles"].as_u64(), Some(CYCLES), "{summary}");
    for key in [
        "cycles",
        "deadline_misses",
        "fallback_periods",
        "safe_state",
        "lost_samples",
        "unanswered_measurements",
        "rms_current_error_a",
        "overruns",
    ] {
        assert_eq!(summary[key], reference[key], "{key}: {summary}");
    }
    assert_eq!(summary["deadline_misses"], 0);
    assert_eq!(summary["lost_samples"], 0);
    check_truncated_recording(&record, true);
}

/// Realtime with a 1 MB file-size limit set on the recorder once it runs: the write fails
/// with `File too large` (SIGXFSZ ignored, the recorder lives on) after exactly 1 MB, and the
/// loop is unaffected: every cycle, in real time, misses within the 1 % of a normal
/// realtime run on this machine (`hil_lossless_lockstep`'s bound), no sample lost.
#[test]
fn a_file_size_limit_mid_realtime_run_ends_the_recording_not_the_run() {
    const LIMIT: u64 = 1_000_000;
    let record = hil_support::scratch_dir("fsize-limit").join("run.mcap");
    let launcher = hil_support::spawn_run(&run_args("realtime", &record));
    let recorder = hil_support::wait_for_child(launcher.id(), "recorder", Duration::from_secs(60))
        .expect("the recorder runs");
    let limit = libc::rlimit {
        rlim_cur: LIMIT,
        rlim_max: LIMIT,
    };
    // SAFETY: plain system call on our child with a valid limit; no old limit is read.
    let rc = unsafe { libc::prlimit(recorder, libc::RLIMIT_FSIZE, &limit, std::ptr::null_mut()) };
    assert_eq!(rc, 0, "prlimit on the recorder");
    let output = launcher.wait_with_output().expect("launcher");
    let summary = hil_support::summary(&output);
    let err = stderr(&output);
    let bytes = failed_after_bytes(&err, &record, "File too large");
    assert_eq!(bytes, LIMIT, "the file ends at the limit");
    assert_eq!(std::fs::metadata(&record).expect("recording").len(), LIMIT);
    check_failed_run_and_summary(&output, &summary);

    assert_eq!(summary["cycles"].as_u64(), Some(CYCLES), "{summary}");
    let loop_s = summary["loop_s"].as_f64().expect("loop_s");
    assert!(
        (3.9..4.5).contains(&loop_s),
        "the loop ran in real time: {loop_s} s"
    );
    let misses = summary["deadline_misses"].as_u64().expect("misses");
    assert!(misses < CYCLES / 100, "{misses} misses of {CYCLES} cycles");
    assert_eq!(summary["lost_samples"], 0, "{summary}");
    check_truncated_recording(&record, false);
}

/// A read-only target: the recorder cannot create the file and the run stops before the
/// plant starts, naming the file and the reason; no service of the run is left.
#[test]
fn a_read_only_target_stops_the_run_before_it_starts() {
    let Some(tmpfs) = Tmpfs::mount("read-only-target", "ro,size=1m") else {
        return;
    };
    let record = tmpfs.0.join("run.mcap");
    let launcher = hil_support::spawn_run(&run_args("lockstep", &record));
    let launcher_pid = launcher.id();
    let output = launcher.wait_with_output().expect("launcher");
    let err = stderr(&output);
    assert!(!output.status.success());
    let message = format!(
        "recorder: error: cannot create recording {}: Read-only file system",
        record.display()
    );
    assert!(err.contains(&message), "`{message}` on stderr:\n{err}");
    assert!(
        err.contains("recorder did not become ready"),
        "the run stopped at the recorder:\n{err}"
    );
    assert!(output.stdout.is_empty(), "no summary: nothing ran");
    assert!(!record.exists());
    // Run ids begin with the launcher's pid.
    let left = services_left(&format!("{launcher_pid}-"));
    assert!(left.is_empty(), "services left: {left:?}");
}
