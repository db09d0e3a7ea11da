//! Issue 5 point 3: realtime runs at 8 and 16 kHz (`--rate-hz`) work, and the plant wakes on
//! an absolute periodic grid: over the run the sampling instants advance by exactly one
//! period per period of the grid (cycles plus the periods the clock skipped after late
//! wake-ups), so nothing drifts, as relative sleeps would (their overshoot of a few us per
//! period adds up to ms over these 0.25 s). Host stalls are counted, not fatal: the test
//! raises `run.max_consecutive_misses` (at 16 kHz the default 10 periods are 0.6 ms).

mod hil_support;

use std::process::Command;

use rsm_ipc::Measurement;
use rsm_recordings::read_recording;

const DURATION_S: f64 = 0.25;

/// The resolved default configuration with the miss limit raised.
fn config_counting_misses(dir: &std::path::Path) -> std::path::PathBuf {
    let output = Command::new(env!("CARGO_BIN_EXE_rsm-hil"))
        .args(["config", "check"])
        .arg(hil_support::default_config())
        .output()
        .expect("rsm-hil config check");
    assert!(output.status.success(), "config check failed");
    let resolved = String::from_utf8(output.stdout).expect("utf-8");
    let key = "max_consecutive_misses = ";
    assert!(resolved.contains(key), "the resolved config has {key}");
    let text: String = resolved
        .lines()
        .map(|line| {
            if line.starts_with(key) {
                format!("{key}1000000\n")
            } else {
                format!("{line}\n")
            }
        })
        .collect();
    let path = dir.join("counting-misses.toml");
    std::fs::write(&path, text).expect("config file");
    path
}

#[test]
fn realtime_runs_at_8_and_16_khz_on_an_absolute_grid() {
    let dir = hil_support::scratch_dir("rates");
    let config = config_counting_misses(&dir);
    for rate_hz in [8000_u32, 16000] {
        let record = dir.join(format!("run-{rate_hz}.mcap"));
        let output = Command::new(env!("CARGO_BIN_EXE_rsm-hil"))
            .arg("run")
            .arg("--config")
            .arg(&config)
            .args(["--rate-hz", &rate_hz.to_string()])
            .args(["--duration", &DURATION_S.to_string(), "--json", "--record"])
            .arg(&record)
            .output()
            .expect("rsm-hil run");
        assert!(
            output.status.success(),
            "{rate_hz} Hz: {}",
            String::from_utf8_lossy(&output.stderr)
        );
        let summary = hil_support::summary(&output);
        let cycles = (f64::from(rate_hz) * DURATION_S).round() as u64;
        assert_eq!(summary["cycles"], cycles, "{rate_hz} Hz");
        assert_eq!(summary["rate_hz"], f64::from(rate_hz), "{rate_hz} Hz");
        let overruns = summary["overruns"].as_u64().expect("overruns");

        let recording = read_recording(&record).expect("the recording is readable");
        let samples: Vec<u64> = recording
            .samples::<Measurement>()
            .map(|m| m.t_sample_ns)
            .collect();
        assert_eq!(samples.len() as u64, cycles, "{rate_hz} Hz");
        let (first, last) = (samples[0], samples[samples.len() - 1]);
        let period_ns = 1e9 / f64::from(rate_hz);
        let grid_periods = (cycles - 1 + overruns) as f64;
        let drift_ns = (last - first) as f64 - grid_periods * period_ns;
        println!(
            "{rate_hz} Hz: {cycles} cycles, {overruns} skipped periods, {} deadline misses, \
             turnaround {}, drift from the grid {:.1} us",
            summary["deadline_misses"],
            summary["turnaround_us"],
            drift_ns * 1e-3
        );
        // The first and last wake-up latencies are all that may differ (1 ms: a host stall
        // on either; relative sleeps would be off by several ms).
        assert!(
            drift_ns.abs() < 1e6,
            "{rate_hz} Hz: the samples drift {drift_ns} ns from the grid"
        );
    }
}
