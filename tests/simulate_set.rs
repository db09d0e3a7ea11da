//! `rsm-hil simulate --set KEY=VALUE` (issue 13, point 1), run as the user runs it: bad
//! overrides exit 2 naming the key, scenario keys change the run exactly as a scenario file
//! with the same content does, and relative paths resolve against the configuration's
//! directory.

mod cli_support;

use std::path::{Path, PathBuf};

use serde_json::Value;

use cli_support::{json_of, rsm_hil};

type TestResult = Result<(), Box<dyn std::error::Error>>;

/// A fresh directory for one test's files.
fn scratch(test: &str) -> PathBuf {
    rsm_test_support::scratch_dir(&format!("rsm-hil-set-{test}"))
}

/// The repository's `config/` directory.
fn config_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("config")
}

/// The metrics without the compute times (wall-clock measurements, not results).
fn without_timing(mut metrics: Value) -> Value {
    if let Some(object) = metrics.as_object_mut() {
        object.remove("compute_us");
    }
    metrics
}

/// `rsm-hil simulate ARGS --json` must exit 2 with every `needles` in stderr.
fn rejects(args: &[&str], needles: &[&str]) {
    let mut all = vec!["simulate"];
    all.extend_from_slice(args);
    all.push("--json");
    let output = rsm_hil(&all);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{args:?}: stderr {stderr}");
    assert!(output.stdout.is_empty(), "{args:?}: printed a summary");
    for needle in needles {
        assert!(
            stderr.contains(needle),
            "{args:?}: `{needle}` not in: {stderr}"
        );
    }
}

/// Out of range, unknown key, wrong type, unknown variant, malformed settings, a scenario key
/// out of range, an index beyond the array: each exits 2 and names the key it is about.
#[test]
fn bad_overrides_exit_2_naming_the_key() {
    rejects(
        &["--set", "plant.dc_link.capacitance_f=0"],
        &["--set plant.dc_link.capacitance_f=0: must be > 0"],
    );
    rejects(
        &["--set", "plant.dc_link.capacitanse_f=1e-3"],
        &[
            "--set plant.dc_link.capacitanse_f=1e-3",
            "unknown field `capacitanse_f`",
        ],
    );
    rejects(
        &["--set", "plant.dc_link.capacitance_f=\"big\""],
        &[
            "--set plant.dc_link.capacitance_f=\"big\"",
            "invalid type: string",
        ],
    );
    rejects(
        &["--set", "controller.kind=mpc"],
        &["--set controller.kind=mpc", "unknown variant `mpc`"],
    );
    rejects(
        &["--set", "plant.dc_link.capacitance_f"],
        &["--set plant.dc_link.capacitance_f: expected KEY=VALUE"],
    );
    rejects(
        &["--set", "plant..capacitance_f=1"],
        &["--set plant..capacitance_f=1", "parts must be non-empty"],
    );
    rejects(
        &["--set", "plant.dc_link.capacitance_f=[1,"],
        &["--set plant.dc_link.capacitance_f=[1,", "is not TOML"],
    );
    rejects(
        &["--set", "scenario.speed_ref_rad_s=5000"],
        &["--set scenario.speed_ref_rad_s=5000: must be in [-1000, 1000]"],
    );
    rejects(
        &["--set", "scenario.torque_steps_nm=[0, 2000]"],
        &[
            "--set scenario.torque_steps_nm=[0, 2000]: scenario.torque_steps_nm[1] = 2000: must be in [-1000, 1000]",
        ],
    );
    rejects(
        &["--set", "scenario.speed_ref=5"],
        &["--set scenario.speed_ref=5", "unknown field `speed_ref`"],
    );
    rejects(
        &["--set", "plant.sensors.current_gain_error[3]=0.1"],
        &[
            "--set plant.sensors.current_gain_error[3]=0.1",
            "index 3 is out of range (the array has 3 values)",
        ],
    );
    // An element of an array set whole: the message names the element's key.
    rejects(
        &["--set", "plant.sensors.current_gain_error=[0, 0.0, nan]"],
        &["--set plant.sensors.current_gain_error=[0, 0.0, nan]: \
             plant.sensors.current_gain_error[2] = nan: must be a finite number"],
    );
    rejects(
        &["--set", "plant.sensors.current_gain_error[1]=inf"],
        &["--set plant.sensors.current_gain_error[1]=inf: must be a finite number"],
    );
    // `run` shares the option and its checks (it fails before starting any process).
    let output = rsm_hil(&["run", "--set", "plant.dc_link.capacitance_f=0"]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "run: {stderr}");
    assert!(
        stderr.contains("--set plant.dc_link.capacitance_f=0: must be > 0"),
        "{stderr}"
    );
}

/// The run of `scenario.*` overrides equals, bit for bit in every metric but the compute
/// times, the run of a scenario file `paper-157.toml` with the same content; a zero torque
/// list gives a zero current reference (the MTPA point of 0 N m is i = 0) and 29 N m a
/// positive i_q reference, so the overrides really reach the run.
#[test]
fn scenario_overrides_equal_a_scenario_file() -> TestResult {
    let dir = scratch("scenario");
    let file = dir.join("paper-157.toml");
    std::fs::write(
        &file,
        "speed_ref_rad_s = 157.0\nsegment_duration_s = 0.02\ntorque_steps_nm = [0.0, 29.0]\n",
    )?;
    let common = [
        "simulate",
        "--set",
        "plant.start.mode=\"at_speed\"",
        "--json",
    ];
    let mut by_file = common.to_vec();
    by_file.extend(["--scenario", file.to_str().ok_or("path")?]);
    let by_set: Vec<&str> = common
        .iter()
        .copied()
        .chain([
            "--set",
            "scenario.segment_duration_s=0.02",
            "--set",
            "scenario.torque_steps_nm=[0.0, 29]",
        ])
        .collect();
    let a = json_of(&rsm_hil(&by_file))?;
    let b = json_of(&rsm_hil(&by_set))?;
    assert_eq!(a["scenario"], "paper-157");
    assert_eq!(a["cycles"], 160, "two 20 ms segments at 4 kHz");
    assert_eq!(without_timing(a), without_timing(b.clone()));
    let steps = b["steps"].as_array().ok_or("steps")?;
    let i_q_29 = steps[1]["i_ref_a"][1].as_f64().ok_or("i_q")?;
    assert!(i_q_29 > 5.0, "29 N m needs q current: {i_q_29}");

    let zero = json_of(&rsm_hil(&[
        "simulate",
        "--set",
        "plant.start.mode=at_speed",
        "--set",
        "scenario.segment_duration_s=0.02",
        "--set",
        "scenario.torque_steps_nm=[0, 0]",
        "--json",
    ]))?;
    for step in zero["steps"].as_array().ok_or("steps")? {
        for axis in 0..2 {
            let i_ref = step["i_ref_a"][axis].as_f64().ok_or("i_ref")?;
            assert!(i_ref.abs() < 1e-9, "zero torque, i_ref = {i_ref}");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}

/// A path set by `--set` resolves against the configuration file's directory, not the
/// working directory (the tests run from the repository root).
#[test]
fn override_paths_resolve_against_the_configuration() -> TestResult {
    let dir = scratch("paths");
    let config = dir.join("bench.toml");
    let abs = |name: &str| config_dir().join(name).display().to_string();
    std::fs::write(
        &config,
        format!(
            "[machine]\ndata_file = \"{}\"\n[controller.model]\nflux_fit_file = \"{}\"\n\
             [run]\nscenarios_directory = \"{}\"\n",
            abs("rsm_fem.json"),
            abs("greybox_fit.toml"),
            abs("scenarios"),
        ),
    )?;
    std::fs::write(
        dir.join("mine.toml"),
        "speed_ref_rad_s = 100.0\nsegment_duration_s = 0.01\ntorque_steps_nm = [10.0]\n",
    )?;
    let config_arg = config.to_str().ok_or("path")?;
    let summary = json_of(&rsm_hil(&[
        "simulate",
        "--config",
        config_arg,
        "--set",
        "run.scenario=\"mine.toml\"",
        "--json",
    ]))?;
    assert_eq!(summary["scenario"], "mine");
    assert_eq!(summary["cycles"], 40);

    // A relative data file is looked for beside the configuration.
    let output = rsm_hil(&[
        "simulate",
        "--config",
        config_arg,
        "--set",
        "machine.data_file=\"elsewhere.json\"",
        "--json",
    ]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{stderr}");
    let expected = format!(
        "--set machine.data_file=\"elsewhere.json\": machine.data_file = \"{}\": cannot read file",
        dir.join("elsewhere.json").display()
    );
    assert!(stderr.contains(&expected), "{stderr}");
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}
