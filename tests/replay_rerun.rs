//! `replay --rerun`: a lockstep recording re-runs bit-identically with the configuration
//! stored in it; a changed recorded number is reported as the first divergence with a
//! non-zero exit; a changed configuration gives per-field differences.

mod replay_support;

use std::error::Error;

use replay_support::{
    config, machine, paper_157_compressed, rsm_hil, short_recording, simulate_cycles, temp_dir,
    texts, write_recording,
};
use rsm_config::ControllerKind;
use rsm_controller::build_controller;
use rsm_hil::replay::{open_recording, rerun};

const CYCLES: u64 = 120;

#[test]
fn a_lockstep_recording_reruns_bit_identically() -> Result<(), Box<dyn Error>> {
    let dir = temp_dir("rerun-identical");
    let path = short_recording(&dir, "run.mcap", CYCLES);
    let loaded = open_recording(&path)?;
    assert!(loaded.warnings.is_empty(), "{:?}", loaded.warnings);
    let config = loaded.stored_config()?;
    let mut controller = build_controller(&config, &machine())?;
    let report = rerun(&loaded.recording, &mut controller);
    assert_eq!(report.cycles, CYCLES);
    assert!(report.identical, "{:?}", report.first_divergence);
    assert_eq!(report.first_divergence, None);
    assert_eq!(report.diffs.len(), 8 + 19);
    assert!(
        report
            .diffs
            .values()
            .all(|d| d.max_abs == 0.0 && d.differing_cycles == 0)
    );
    assert_eq!(
        (
            report.unanswered_measurements,
            report.missing_setpoints,
            report.missing_states
        ),
        (0, 0, 0)
    );

    let output = rsm_hil(&["replay", &path.display().to_string(), "--rerun", "--json"]);
    let (stdout, stderr) = texts(&output);
    assert_eq!(output.status.code(), Some(0), "{stderr}");
    let json: serde_json::Value = serde_json::from_str(&stdout)?;
    assert_eq!(json["cycles"], CYCLES);
    assert_eq!(json["identical"], true);
    assert!(json["first_divergence"].is_null());
    let max = json["max_abs_diff"].as_object().ok_or("max_abs_diff")?;
    assert_eq!(max.len(), 27);
    assert!(max.values().all(|v| v.as_f64() == Some(0.0)));
    assert!(max.contains_key("actuation.u_alpha_beta_v[0]"));
    assert!(max.contains_key("state.psi_est_dq_wb[1]"));
    Ok(())
}

#[test]
fn a_changed_recorded_number_is_the_first_divergence() -> Result<(), Box<dyn Error>> {
    let dir = temp_dir("rerun-divergence");
    let config = config(ControllerKind::Nmpc);
    let mut records = simulate_cycles(&config, paper_157_compressed(&config, 0.01), 60);
    let recorded = records[37].actuation.duty_abc[2];
    let changed = f64::from_bits(recorded.to_bits() ^ 1);
    records[37].actuation.duty_abc[2] = changed;
    let path = dir.join("tampered.mcap");
    write_recording(&path, &config, &records);

    let output = rsm_hil(&["replay", &path.display().to_string(), "--rerun", "--json"]);
    let (stdout, stderr) = texts(&output);
    assert_eq!(output.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("diverges from the recording at cycle 37"),
        "{stderr}"
    );
    let json: serde_json::Value = serde_json::from_str(&stdout)?;
    assert_eq!(json["identical"], false);
    let d = &json["first_divergence"];
    assert_eq!(d["cycle"], 37);
    assert_eq!(d["field"], "actuation.duty_abc[2]");
    assert_eq!(d["recorded"].as_f64(), Some(changed));
    assert_eq!(d["rerun"].as_f64(), Some(recorded));
    // Only that number differs: the inputs of later cycles are the recorded ones.
    let max = json["max_abs_diff"].as_object().ok_or("max_abs_diff")?;
    let nonzero: Vec<_> = max
        .iter()
        .filter(|(_, v)| v.as_f64() != Some(0.0))
        .collect();
    assert_eq!(nonzero.len(), 1, "{nonzero:?}");

    let output = rsm_hil(&["replay", &path.display().to_string(), "--rerun"]);
    let (stdout, _) = texts(&output);
    assert_eq!(output.status.code(), Some(1));
    assert!(
        stdout.contains("first divergence:         cycle 37, actuation.duty_abc[2]"),
        "{stdout}"
    );
    Ok(())
}

#[test]
fn a_changed_configuration_gives_per_field_differences() -> Result<(), Box<dyn Error>> {
    let dir = temp_dir("rerun-changed-config");
    let path = short_recording(&dir, "run.mcap", CYCLES);
    let mut other = config(ControllerKind::Pi);
    other.run.mode = rsm_config::RunMode::Lockstep;
    let other_path = dir.join("pi.toml");
    std::fs::write(&other_path, other.to_toml_string()?)?;

    let output = rsm_hil(&[
        "replay",
        &path.display().to_string(),
        "--rerun",
        "--controller-config",
        &other_path.display().to_string(),
        "--json",
    ]);
    let (stdout, stderr) = texts(&output);
    assert_eq!(output.status.code(), Some(0), "{stderr}");
    let json: serde_json::Value = serde_json::from_str(&stdout)?;
    assert_eq!(json["identical"], false);
    assert_eq!(json["cycles"], CYCLES);
    let max = &json["max_abs_diff"];
    let rms = &json["rms_diff"];
    for field in ["actuation.u_alpha_beta_v[0]", "state.u_cmd_dq_v[1]"] {
        let (m, r) = (
            max[field].as_f64().ok_or(field)?,
            rms[field].as_f64().ok_or(field)?,
        );
        assert!(m > 0.0 && r > 0.0 && r <= m, "{field}: max {m}, rms {r}");
    }
    // The measured current is a function of the recorded measurement alone.
    assert_eq!(max["state.i_meas_dq_a[0]"].as_f64(), Some(0.0));

    let output = rsm_hil(&[
        "replay",
        &path.display().to_string(),
        "--rerun",
        "--controller-config",
        &other_path.display().to_string(),
    ]);
    let (stdout, _) = texts(&output);
    assert_eq!(output.status.code(), Some(0));
    assert!(
        stdout.contains("max |diff|") && stdout.contains("RMS diff"),
        "{stdout}"
    );
    Ok(())
}

#[test]
fn a_hil_lockstep_run_reruns_bit_identically() -> Result<(), Box<dyn Error>> {
    let dir = temp_dir("rerun-hil-run");
    let path = dir.join("run.mcap");
    let config = replay_support::repo().join("config").join("default.toml");
    let output = rsm_hil(&[
        "run",
        "--config",
        &config.display().to_string(),
        "--mode",
        "lockstep",
        "--duration",
        "0.02",
        "--record",
        &path.display().to_string(),
    ]);
    assert_eq!(output.status.code(), Some(0), "{}", texts(&output).1);
    let output = rsm_hil(&["replay", &path.display().to_string(), "--rerun", "--json"]);
    let (stdout, stderr) = texts(&output);
    assert_eq!(output.status.code(), Some(0), "{stdout}{stderr}");
    let json: serde_json::Value = serde_json::from_str(&stdout)?;
    assert_eq!(json["cycles"], 80);
    assert_eq!(json["identical"], true);
    Ok(())
}

/// The re-run reports its progress every `RERUN_PROGRESS_CYCLES` measurements and at the
/// end, with the measurement count as the total (the status line of `replay --rerun`).
#[test]
fn a_rerun_reports_its_progress() -> Result<(), Box<dyn Error>> {
    use rsm_hil::replay::rerun::{RERUN_PROGRESS_CYCLES, rerun_with_progress};
    const LONG: u64 = 2500;
    let dir = temp_dir("rerun-progress");
    let path = short_recording(&dir, "run.mcap", LONG);
    let loaded = open_recording(&path)?;
    let config = loaded.stored_config()?;
    let mut controller = build_controller(&config, &machine())?;
    let mut calls = Vec::new();
    let report = rerun_with_progress(&loaded.recording, &mut controller, &mut |done, total| {
        calls.push((done, total));
    });
    assert!(report.identical);
    let expected: Vec<(u64, u64)> = (0..LONG)
        .step_by(RERUN_PROGRESS_CYCLES as usize)
        .chain([LONG])
        .map(|done| (done, LONG))
        .collect();
    assert_eq!(calls, expected);
    Ok(())
}

/// On a terminal (a pseudo-terminal of `script`) `replay --rerun` draws its status line and
/// then prints the report; without a terminal, or with `--json`, stdout is the report only.
#[test]
fn a_rerun_shows_a_status_line_on_a_terminal_only() -> Result<(), Box<dyn Error>> {
    use std::io::{BufRead as _, BufReader};
    use std::process::{Command, Stdio};
    let dir = temp_dir("rerun-status");
    let path = short_recording(&dir, "run.mcap", CYCLES);
    let command = format!(
        "{} replay {} --rerun",
        env!("CARGO_BIN_EXE_rsm-hil"),
        path.display()
    );
    let mut child = Command::new("script")
        .args(["-q", "-e", "-c", &command, "/dev/null"])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()?;
    let mut text = String::new();
    let mut reader = BufReader::new(child.stdout.take().ok_or("stdout")?);
    let mut buf = Vec::new();
    while reader.read_until(b'\r', &mut buf).unwrap_or(0) > 0 {
        text.push_str(&String::from_utf8_lossy(&buf));
        buf.clear();
    }
    assert!(child.wait()?.success(), "{text}");
    assert!(
        text.contains(&format!("/{CYCLES} cycles,")) && text.contains("left"),
        "no status line:\n{text}"
    );
    assert!(
        text.contains("identical:                yes"),
        "no report:\n{text}"
    );
    for args in [
        vec!["replay", path.to_str().ok_or("path")?, "--rerun"],
        vec!["replay", path.to_str().ok_or("path")?, "--rerun", "--json"],
    ] {
        let (stdout, _) = texts(&rsm_hil(&args));
        assert!(
            !stdout.contains(" cycles, ") && !stdout.contains('\r'),
            "a status line without a terminal ({args:?}):\n{stdout}"
        );
    }
    Ok(())
}
