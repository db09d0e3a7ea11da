//! `rsm-hil report`: the figures are valid PNG files of plausible size, `summary.json` has
//! the keys of `run --json`, and `--compare` draws two runs side by side.

mod replay_support;

use std::error::Error;
use std::path::Path;

use replay_support::{
    config, paper_157_compressed, rsm_hil, simulate_cycles, temp_dir, texts, write_recording,
};
use rsm_config::ControllerKind;

const CYCLES: u64 = 400;
const FIGURES: [&str; 5] = [
    "currents.png",
    "voltage.png",
    "turnaround.png",
    "torque_speed.png",
    "dc_link.png",
];

/// The width and height of a PNG file, after checking its signature and IHDR chunk.
fn png_size(path: &Path) -> Result<(u32, u32), Box<dyn Error>> {
    let bytes = std::fs::read(path)?;
    let signature = [0x89, b'P', b'N', b'G', b'\r', b'\n', 0x1a, b'\n'];
    if bytes.len() < 33 || bytes[..8] != signature || &bytes[12..16] != b"IHDR" {
        return Err(format!("{} is not a PNG file", path.display()).into());
    }
    let word =
        |at: usize| u32::from_be_bytes([bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]]);
    if !bytes.ends_with(&[0xae, 0x42, 0x60, 0x82]) {
        return Err(format!("{} lacks its IEND chunk", path.display()).into());
    }
    Ok((word(16), word(20)))
}

fn record(dir: &Path, name: &str, kind: ControllerKind) -> std::path::PathBuf {
    record_with_rms(dir, name, kind).0
}

/// [`record`] and the RMS current error of the recorded cycles, computed here from the
/// in-process records (`|i_ref,k - i_k|` with the plant's true current,
/// [`rsm_hil::simulation::CycleRecord::current_error_a`]).
fn record_with_rms(dir: &Path, name: &str, kind: ControllerKind) -> (std::path::PathBuf, f64) {
    let config = config(kind);
    let records = simulate_cycles(&config, paper_157_compressed(&config, 0.025), CYCLES);
    let path = dir.join(name);
    write_recording(&path, &config, &records);
    let sum_sq: f64 = records.iter().map(|r| r.current_error_a().powi(2)).sum();
    (path, (sum_sq / records.len() as f64).sqrt())
}

#[test]
fn a_report_draws_every_figure_and_the_summary() -> Result<(), Box<dyn Error>> {
    let dir = temp_dir("report-single");
    let (path, expected_rms) = record_with_rms(&dir, "nmpc.mcap", ControllerKind::Nmpc);
    let output = rsm_hil(&["report", &path.display().to_string(), "--json"]);
    let (stdout, stderr) = texts(&output);
    assert_eq!(output.status.code(), Some(0), "{stderr}");
    let json: serde_json::Value = serde_json::from_str(&stdout)?;

    // Default output directory: <stem>-report next to the recording.
    let out = dir.join("nmpc-report");
    for name in FIGURES {
        let figure = out.join(name);
        let (w, h) = png_size(&figure)?;
        assert!(
            (800..=4000).contains(&w) && (300..=4000).contains(&h),
            "{name}: {w}x{h}"
        );
        let size = std::fs::metadata(&figure)?.len();
        // A drawn figure compresses to tens of kB; a blank one to a few.
        assert!(size > 15_000, "{name}: {size} bytes");
    }
    assert_eq!(
        json["figures"].as_array().map(Vec::len),
        Some(FIGURES.len())
    );

    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json"))?)?;
    assert_eq!(summary, json["summary"]);
    assert_eq!(summary["cycles"], CYCLES);
    assert_eq!(summary["deadline_misses"], 0);
    for key in ["p50", "p99", "p999", "max"] {
        let v = summary["turnaround_us"][key].as_f64().ok_or(key)?;
        assert!(v > 0.0, "{key}: {v}");
    }
    let p = &summary["turnaround_us"];
    assert!(p["p50"].as_f64() <= p["p99"].as_f64() && p["p99"].as_f64() <= p["max"].as_f64());
    let rms = summary["rms_current_error_a"].as_f64().ok_or("rms")?;
    // The RMS of the recorded cycles' current errors, computed from the records (summed in
    // another order: equal up to rounding). Steps of up to 58 N m: a few A, not zero.
    assert!(
        (rms - expected_rms).abs() <= 1e-9 * expected_rms,
        "report {rms} A, records {expected_rms} A"
    );
    assert!(expected_rms > 0.1, "{expected_rms}");
    assert_eq!(summary["recording"], path.display().to_string());
    assert_eq!(summary["controller"], "nmpc");
    assert!(summary.get("compare").is_none());
    Ok(())
}

#[test]
fn compare_puts_two_runs_side_by_side() -> Result<(), Box<dyn Error>> {
    let dir = temp_dir("report-compare");
    let nmpc = record(&dir, "nmpc.mcap", ControllerKind::Nmpc);
    let pi = record(&dir, "pi.mcap", ControllerKind::Pi);
    let single = dir.join("single");
    let both = dir.join("both");
    let run = |args: &[&str]| {
        let output = rsm_hil(args);
        assert_eq!(output.status.code(), Some(0), "{}", texts(&output).1);
    };
    run(&[
        "report",
        &nmpc.display().to_string(),
        "--out",
        &single.display().to_string(),
    ]);
    run(&[
        "report",
        &nmpc.display().to_string(),
        "--compare",
        &pi.display().to_string(),
        "--out",
        &both.display().to_string(),
    ]);
    for name in FIGURES {
        let (w1, h1) = png_size(&single.join(name))?;
        let (w2, h2) = png_size(&both.join(name))?;
        assert_eq!((w2, h2), (2 * w1, h1), "{name}");
    }
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(both.join("summary.json"))?)?;
    assert_eq!(summary["controller"], "nmpc");
    assert_eq!(summary["compare"]["controller"], "pi");
    assert_eq!(summary["compare"]["cycles"], CYCLES);
    Ok(())
}
