//! Scenario files: the paper's two scenarios, the torque profile, strict parsing.

mod common;

use common::{TestDir, assert_contains_all, config_dir};
use rsm_config::{ConfigError, Scenario};

const PAPER_STEPS_NM: [f64; 9] = [0.0, 29.0, 14.5, 58.0, 0.0, -58.0, -14.5, -29.0, 0.0];

fn scenarios_dir() -> std::path::PathBuf {
    config_dir().join("scenarios")
}

#[test]
fn paper_scenarios_load_by_name() {
    for (name, speed) in [("paper-157", 157.0), ("paper-165", 165.0)] {
        let scenario = Scenario::load_by_name_or_path(name, &scenarios_dir()).expect(name);
        assert_eq!(scenario.name, name);
        assert_eq!(scenario.speed_ref_rad_s, speed);
        assert_eq!(scenario.segment_duration_s, 0.25);
        assert_eq!(scenario.torque_steps_nm, PAPER_STEPS_NM);
        assert_eq!(scenario.start_time_s, 0.0);
        assert!((scenario.duration_s() - 2.25).abs() < 1e-12);
        assert!(!scenario.description.is_empty());
    }
}

#[test]
fn scenario_loads_by_path() {
    let path = scenarios_dir().join("paper-165.toml");
    let scenario =
        Scenario::load_by_name_or_path(&path.display().to_string(), "/nonexistent".as_ref())
            .expect("by path");
    assert_eq!(scenario.speed_ref_rad_s, 165.0);
}

#[test]
fn torque_reference_follows_the_segments() {
    let scenario =
        Scenario::load_by_name_or_path("paper-157", &scenarios_dir()).expect("paper-157");
    for (segment, &torque) in PAPER_STEPS_NM.iter().enumerate() {
        let mid = (segment as f64 + 0.5) * 0.25;
        assert_eq!(scenario.torque_ref_at(mid), torque, "segment {segment}");
    }
    // Every sampling instant k * T_s at 4 kHz falls into segment k / 1000, boundaries included.
    let period_s = 2.5e-4;
    for k in 0..9000_u32 {
        let expected = PAPER_STEPS_NM[(k / 1000) as usize];
        assert_eq!(
            scenario.torque_ref_at(f64::from(k) * period_s),
            expected,
            "k = {k}"
        );
    }
    assert_eq!(scenario.torque_ref_at(-1e-3), 0.0);
    assert_eq!(scenario.torque_ref_at(f64::NAN), 0.0);
    assert_eq!(scenario.torque_ref_at(100.0), 0.0);
}

/// At 3 kHz with 0.1 s segments, a plain floor(k * T_s / 0.1) puts 12 of the first 20
/// boundaries into the previous segment; the reference must not.
#[test]
fn segment_boundaries_are_robust_to_rounding() {
    let dir = TestDir::new("rounding");
    let steps: Vec<String> = (0..20).map(|i| format!("{i}.0")).collect();
    let path = dir.write(
        "steps.toml",
        &format!(
            "speed_ref_rad_s = 100.0\nsegment_duration_s = 0.1\ntorque_steps_nm = [{}]\n",
            steps.join(", ")
        ),
    );
    let scenario = Scenario::load(&path).expect("valid");
    let period_s = 1.0 / 3000.0;
    for k in 0..6000_u32 {
        let expected = f64::from(k / 300);
        assert_eq!(
            scenario.torque_ref_at(f64::from(k) * period_s),
            expected,
            "k = {k}"
        );
    }
}

#[test]
fn start_time_delays_the_profile() {
    let dir = TestDir::new("start-time");
    let path = dir.write(
        "late.toml",
        "speed_ref_rad_s = 100.0\nsegment_duration_s = 0.1\ntorque_steps_nm = [10.0, 20.0]\nstart_time_s = 0.5\n",
    );
    let scenario = Scenario::load(&path).expect("valid");
    assert_eq!(scenario.torque_ref_at(0.49), 0.0);
    assert_eq!(scenario.torque_ref_at(0.5), 10.0);
    assert_eq!(scenario.torque_ref_at(0.65), 20.0);
    assert_eq!(scenario.torque_ref_at(5.0), 20.0);
    assert!((scenario.duration_s() - 0.7).abs() < 1e-12);
    assert_eq!(scenario.description, "");
}

fn scenario_error(dir: &TestDir, text: &str) -> String {
    let path = dir.write("bad.toml", text);
    Scenario::load(&path)
        .expect_err("must be rejected")
        .to_string()
}

#[test]
fn scenario_errors_name_file_key_and_reason() {
    let dir = TestDir::new("scenario-errors");
    let valid = "speed_ref_rad_s = 157.0\nsegment_duration_s = 0.25\ntorque_steps_nm = [0.0]\n";
    let message = scenario_error(&dir, &format!("{valid}torque_step_nm = [1.0]\n"));
    assert_contains_all(
        &message,
        &["bad.toml", "line 4", "torque_step_nm", "unknown field"],
    );
    let message = scenario_error(&dir, "speed_ref_rad_s = 157.0\nsegment_duration_s = 0.25\n");
    assert_contains_all(&message, &["bad.toml", "missing field `torque_steps_nm`"]);
    let message = scenario_error(
        &dir,
        "speed_ref_rad_s = 157.0\nsegment_duration_s = 0\ntorque_steps_nm = []\n",
    );
    assert_contains_all(
        &message,
        &[
            "bad.toml: segment_duration_s = 0: must be > 0",
            "bad.toml: torque_steps_nm = (0 values): must have 1..=100000 values",
        ],
    );
    let message = scenario_error(
        &dir,
        "speed_ref_rad_s = nan\nsegment_duration_s = 0.25\ntorque_steps_nm = [0.0, 1e6]\n",
    );
    assert_contains_all(
        &message,
        &[
            "bad.toml: speed_ref_rad_s = nan: must be a finite number",
            "bad.toml: torque_steps_nm[1] = 1000000: must be in [-1000, 1000]",
        ],
    );
}

#[test]
fn unknown_scenario_name_names_the_file_looked_for() {
    let err = Scenario::load_by_name_or_path("paper-999", &scenarios_dir()).expect_err("absent");
    assert!(
        matches!(err, ConfigError::ScenarioNotFound { .. }),
        "{err:?}"
    );
    assert_contains_all(
        &err.to_string(),
        &["paper-999", "paper-999.toml", "not found"],
    );
}
