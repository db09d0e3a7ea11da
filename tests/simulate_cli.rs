//! `rsm-hil simulate` and `rsm-hil bench controller`, run as the user runs them: the JSON
//! shapes, the CSV file, the human summary, and bad input (exit code 2).

mod cli_support;

use std::path::{Path, PathBuf};
use std::process::Output;

use cli_support::{json_of, keys, rsm_hil};

type TestResult = Result<(), Box<dyn std::error::Error>>;

/// A fresh directory for one test's files.
fn scratch(test: &str) -> PathBuf {
    rsm_test_support::scratch_dir(&format!("rsm-hil-{test}"))
}

/// A short scenario file: 0 and 29 N*m of 20 ms each at 157 rad/s (160 cycles).
fn short_scenario(dir: &Path) -> String {
    let path = dir.join("short.toml");
    std::fs::write(
        &path,
        "speed_ref_rad_s = 157.0\nsegment_duration_s = 0.02\ntorque_steps_nm = [0.0, 29.0]\n",
    )
    .expect("write scenario");
    path.display().to_string()
}

fn assert_bad_input(output: &Output, mentions: &str) {
    assert_eq!(
        output.status.code(),
        Some(2),
        "stderr: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains(mentions), "{stderr:?} lacks {mentions:?}");
}

#[test]
fn simulate_json_has_exactly_the_documented_keys() -> TestResult {
    let dir = scratch("json");
    let scenario = short_scenario(&dir);
    for controller in ["nmpc", "pi"] {
        let json = json_of(&rsm_hil(&[
            "simulate",
            "--scenario",
            &scenario,
            "--controller",
            controller,
            "--json",
        ]))?;
        assert_eq!(
            keys(&json),
            [
                "compute_us",
                "controller",
                "cycles",
                "disk_violations",
                "hexagon_violations",
                "max_current_error_a",
                "qp_failures",
                "rms_current_error_a",
                "scenario",
                "steps"
            ]
        );
        assert_eq!(json["controller"], controller);
        assert_eq!(json["scenario"], "short");
        assert_eq!(json["cycles"], 160);
        assert_eq!(keys(&json["compute_us"]), ["max", "p50", "p99"]);
        let steps = json["steps"].as_array().expect("steps");
        assert_eq!(steps.len(), 2);
        for (step, (t_s, torque)) in steps.iter().zip([(0.0, 0.0), (0.02, 29.0)]) {
            assert_eq!(
                keys(step),
                [
                    "i_ref_a",
                    "reached",
                    "settling_time_s",
                    "steady_error_a",
                    "t_s",
                    "torque_ref_nm",
                    "voltage_saturated_fraction"
                ]
            );
            assert_eq!(step["t_s"].as_f64(), Some(t_s));
            assert_eq!(step["torque_ref_nm"].as_f64(), Some(torque));
            assert_eq!(step["i_ref_a"].as_array().map(Vec::len), Some(2));
            assert!(step["reached"].is_boolean());
            assert!(step["settling_time_s"].is_null() || step["settling_time_s"].is_f64());
        }
    }
    std::fs::remove_dir_all(dir)?;
    Ok(())
}

#[test]
fn simulate_csv_has_a_row_per_cycle_and_units() -> TestResult {
    let dir = scratch("csv");
    let scenario = short_scenario(&dir);
    let csv = dir.join("cycles.csv");
    let output = rsm_hil(&[
        "simulate",
        "--scenario",
        &scenario,
        "--vsi",
        "switching",
        "--csv",
        &csv.display().to_string(),
    ]);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let summary = String::from_utf8(output.stdout)?;
    assert!(
        summary.contains("controller nmpc, scenario short"),
        "{summary}"
    );
    assert!(summary.contains("vsi switching, 160 cycles"), "{summary}");
    let text = std::fs::read_to_string(&csv)?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    let units = ["_s", "_nm", "_a", "_wb", "_v", "_rad_s", "_ns"];
    let flags = [
        "k",
        "qp_status",
        "qp_iterations",
        "solver_failed",
        "outside_safety_hexagon",
        "outside_disk",
        "inverter_hexagon_limited",
    ];
    for name in &header {
        assert!(
            units.iter().any(|u| name.ends_with(u)) || flags.contains(name),
            "column {name} without a unit"
        );
    }
    let rows: Vec<&str> = lines.collect();
    assert_eq!(rows.len(), 160);
    for (k, row) in rows.iter().enumerate() {
        let fields: Vec<&str> = row.split(',').collect();
        assert_eq!(fields.len(), header.len(), "row {k}");
        assert_eq!(fields[1].parse::<u64>()?, k as u64);
        for field in fields {
            let value: f64 = field.parse()?;
            assert!(value.is_finite(), "row {k}: {field}");
        }
    }
    std::fs::remove_dir_all(dir)?;
    Ok(())
}

#[test]
fn bench_controller_json() -> TestResult {
    let dir = scratch("bench");
    let scenario = short_scenario(&dir);
    let json = json_of(&rsm_hil(&[
        "bench",
        "controller",
        "--scenario",
        &scenario,
        "--shooting-intervals",
        "10",
        "--json",
    ]))?;
    assert_eq!(
        keys(&json),
        [
            "clock_ns",
            "controller",
            "cycles",
            "loop_s",
            "qp_iterations",
            "scenario",
            "shooting_intervals",
            "stages_us"
        ]
    );
    assert_eq!(json["shooting_intervals"], 10);
    assert_eq!(json["cycles"], 160);
    assert_eq!(json["controller"], "nmpc");
    let stages = &json["stages_us"];
    assert_eq!(
        keys(stages),
        [
            "ekf",
            "feedback_call",
            "rti_feedback",
            "rti_preparation",
            "whole_cycle"
        ]
    );
    for (name, stage) in stages.as_object().expect("stages") {
        assert_eq!(keys(stage), ["max", "p50", "p99", "p99_9"], "{name}");
        let p = |key: &str| stage[key].as_f64().expect("number");
        assert!(p("p50") > 0.0, "{name}");
        assert!(p("p50") <= p("p99") && p("p99") <= p("p99_9") && p("p99_9") <= p("max"));
    }
    std::fs::remove_dir_all(dir)?;
    Ok(())
}

#[test]
fn bad_input_exits_with_code_2() -> TestResult {
    let dir = scratch("bad");
    let scenario = short_scenario(&dir);
    assert_bad_input(
        &rsm_hil(&["simulate", "--config", "config/missing.toml"]),
        "config/missing.toml",
    );
    assert_bad_input(
        &rsm_hil(&["simulate", "--scenario", "no-such-scenario"]),
        "scenario `no-such-scenario` not found",
    );
    let invalid = dir.join("invalid.toml");
    std::fs::write(
        &invalid,
        "speed_ref_rad_s = 157.0\nsegment_duration_s = -1.0\ntorque_steps_nm = [0.0]\n",
    )?;
    assert_bad_input(
        &rsm_hil(&["simulate", "--scenario", &invalid.display().to_string()]),
        "segment_duration_s",
    );
    let long = dir.join("long.toml");
    std::fs::write(
        &long,
        "speed_ref_rad_s = 157.0\nsegment_duration_s = 3600.0\ntorque_steps_nm = [0.0]\n",
    )?;
    assert_bad_input(
        &rsm_hil(&["simulate", "--scenario", &long.display().to_string()]),
        "more than the 2000000",
    );
    assert_bad_input(
        &rsm_hil(&["simulate", "--controller", "lqr"]),
        "invalid value 'lqr'",
    );
    for n in ["0", "21"] {
        assert_bad_input(
            &rsm_hil(&[
                "bench",
                "controller",
                "--scenario",
                &scenario,
                "--shooting-intervals",
                n,
            ]),
            "--shooting-intervals",
        );
    }
    std::fs::remove_dir_all(dir)?;
    Ok(())
}
