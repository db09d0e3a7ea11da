//! `rsm-hil mtpa` and `rsm-hil speed-limit`, run as the user runs them: JSON shapes and
//! values, the paper's 58 N*m operating point and speed limit, bad input.

mod cli_support;

use std::path::Path;

use serde_json::Value;

use cli_support::{json_of, keys, rsm_hil};

type TestResult = Result<(), Box<dyn std::error::Error>>;

fn number(value: &Value, key: &str) -> f64 {
    value[key]
        .as_f64()
        .unwrap_or_else(|| panic!("{key} missing in {value}"))
}

/// Default table: 41 points over ±72 N*m, exactly the documented keys, each point's
/// torque by eq. 2 from its own current and flux equal to the requested torque (the
/// JSON carries 17 significant digits, so to 1e-9 N*m).
#[test]
fn mtpa_json_table() -> TestResult {
    let json = json_of(&rsm_hil(&["mtpa", "--json"]))?;
    assert_eq!(keys(&json), ["points"]);
    let points = json["points"].as_array().expect("points array");
    assert_eq!(points.len(), 41);
    for (k, p) in points.iter().enumerate() {
        assert_eq!(
            keys(p),
            ["i_d_a", "i_q_a", "psi_d_wb", "psi_q_wb", "torque_nm"]
        );
        let m = number(p, "torque_nm");
        assert!((m - (-72.0 + 3.6 * k as f64)).abs() < 1e-12, "{p}");
        let eq2 = 3.0
            * (number(p, "i_q_a") * number(p, "psi_d_wb")
                - number(p, "i_d_a") * number(p, "psi_q_wb"));
        assert!((eq2 - m).abs() < 1e-9, "{p}: {eq2}");
    }
    assert_eq!(number(&points[20], "i_d_a"), 0.0);
    assert_eq!(number(&points[20], "i_q_a"), 0.0);
    Ok(())
}

#[test]
fn mtpa_options_and_human_table() -> TestResult {
    let json = json_of(&rsm_hil(&[
        "mtpa",
        "--points",
        "5",
        "--max-torque",
        "58",
        "--json",
    ]))?;
    let points = json["points"].as_array().expect("points array");
    let torques: Vec<f64> = points.iter().map(|p| number(p, "torque_nm")).collect();
    assert_eq!(torques, [-58.0, -29.0, 0.0, 29.0, 58.0]);
    let output = rsm_hil(&["mtpa", "--points", "3", "--max-torque", "58"]);
    assert!(output.status.success());
    let text = String::from_utf8(output.stdout)?;
    assert!(
        text.contains("torque N*m") && text.contains("psi_q Wb"),
        "{text}"
    );
    assert_eq!(text.lines().count(), 2 + 3, "{text}");
    Ok(())
}

/// The paper's 58 N*m point: i_ref = (16.45, 31.99) A, psi_ref = (0.819, 0.417) Wb, and
/// omega_m* = 169.32 rad/s. The smooth map's MTPA point differs from the authors' LUT by
/// the interpolation (within 0.2 A, 5 mWb), which moves the speed limit by < 0.5 rad/s.
#[test]
fn speed_limit_at_58_nm() -> TestResult {
    let json = json_of(&rsm_hil(&["speed-limit", "--torque", "58", "--json"]))?;
    assert_eq!(
        keys(&json),
        [
            "i_d_a",
            "i_q_a",
            "omega_el_rad_s",
            "omega_m_rad_s",
            "psi_d_wb",
            "psi_q_wb",
            "torque_nm"
        ]
    );
    assert_eq!(number(&json, "torque_nm"), 58.0);
    let eq2 = 3.0
        * (number(&json, "i_q_a") * number(&json, "psi_d_wb")
            - number(&json, "i_d_a") * number(&json, "psi_q_wb"));
    assert!((eq2 - 58.0).abs() < 1e-9, "{json}");
    assert!((number(&json, "i_d_a") - 16.45).abs() < 0.2, "{json}");
    assert!((number(&json, "i_q_a") - 31.99).abs() < 0.2, "{json}");
    assert!((number(&json, "psi_d_wb") - 0.819).abs() < 5e-3, "{json}");
    assert!((number(&json, "psi_q_wb") - 0.417).abs() < 5e-3, "{json}");
    let omega_m = number(&json, "omega_m_rad_s");
    assert!((omega_m - 169.32).abs() < 0.5, "{json}");
    assert_eq!(number(&json, "omega_el_rad_s"), 2.0 * omega_m);
    Ok(())
}

/// Lower u_dc or higher R_s lowers the limit; R_s = 0.4 raises it by about 0.6 rad/s as
/// in the paper (169.32 -> 169.92 at the authors' point).
#[test]
fn speed_limit_options() -> TestResult {
    let omega = |args: &[&str]| -> Result<f64, Box<dyn std::error::Error>> {
        let mut all = vec!["speed-limit", "--json"];
        all.extend_from_slice(args);
        Ok(number(&json_of(&rsm_hil(&all))?, "omega_m_rad_s"))
    };
    let default = omega(&["--torque", "58"])?;
    assert_eq!(
        omega(&["--torque", "58", "--udc", "556", "--rs", "0.45"])?,
        default
    );
    let table_rs = omega(&["--torque", "58", "--rs", "0.4"])?;
    assert!(
        (table_rs - default - 0.6).abs() < 0.05,
        "{default} {table_rs}"
    );
    assert!(omega(&["--torque", "58", "--udc", "500"])? < default);
    let negative = json_of(&rsm_hil(&["speed-limit", "--torque", "-58", "--json"]))?;
    assert!(number(&negative, "i_q_a") < 0.0 && number(&negative, "omega_m_rad_s") > 0.0);
    Ok(())
}

#[test]
fn bad_machine_path_exits_2_naming_the_file() {
    for args in [
        &["mtpa", "--machine", "no/such/machine.json"][..],
        &[
            "speed-limit",
            "--torque",
            "58",
            "--machine",
            "no/such/machine.json",
        ][..],
    ] {
        let output = rsm_hil(args);
        assert_eq!(output.status.code(), Some(2), "{args:?}");
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(stderr.contains("no/such/machine.json"), "{stderr}");
        assert!(output.stdout.is_empty());
    }
}

/// A machine file with a corrupted table: exit 2, the file and the field named.
#[test]
fn invalid_machine_file_exits_2_naming_the_field() -> TestResult {
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/rsm_fem.json");
    let mut json: Value = serde_json::from_str(&std::fs::read_to_string(shipped)?)?;
    json["fem"]["i_q_a"][3] = Value::from(100.0);
    let dir = rsm_test_support::scratch_dir("rsm-hil-mtpa-cli");
    let path = dir.join("bad_machine.json");
    std::fs::write(&path, serde_json::to_string(&json)?)?;
    let path_text = path.display().to_string();
    let output = rsm_hil(&["mtpa", "--machine", &path_text]);
    assert_eq!(output.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.contains(&format!(
            "{path_text}: fem.i_q_a[4]: not strictly increasing"
        )),
        "{stderr}"
    );
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

#[test]
fn bad_arguments_are_usage_errors() {
    for args in [
        &["mtpa", "--points", "1"][..],
        &["mtpa", "--max-torque", "-3"][..],
        &["mtpa", "--max-torque", "nan"][..],
        &["speed-limit"][..],
        &["speed-limit", "--torque", "inf"][..],
        &["speed-limit", "--torque", "58", "--udc", "0"][..],
        &["speed-limit", "--torque", "58", "--rs", "-1"][..],
    ] {
        let output = rsm_hil(args);
        assert_eq!(output.status.code(), Some(2), "{args:?}");
    }
}

#[test]
fn help_documents_the_options() {
    for (command, options) in [
        (
            "mtpa",
            &["--points", "--max-torque", "--machine", "--json"][..],
        ),
        (
            "speed-limit",
            &["--torque", "--udc", "--rs", "--machine", "--json"][..],
        ),
    ] {
        let output = rsm_hil(&[command, "--help"]);
        assert!(output.status.success());
        let help = String::from_utf8_lossy(&output.stdout);
        for option in options {
            assert!(help.contains(option), "{command}: {option} in {help}");
        }
    }
}
