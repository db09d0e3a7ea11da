//! Loading and validating the machine data file: the shipped file loads; every rule
//! rejects a corrupted copy (written to a temp dir) with an error naming the file and the
//! field.

use std::path::{Path, PathBuf};

use rsm_machine::fem::{MachineData, MachineDataError, Problem};
use serde_json::Value;

type TestResult = Result<(), Box<dyn std::error::Error>>;

fn shipped_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/rsm_fem.json")
}

fn shipped_json() -> Result<Value, Box<dyn std::error::Error>> {
    Ok(serde_json::from_str(&std::fs::read_to_string(
        shipped_path(),
    )?)?)
}

/// Writes `text` to a fresh file in its own temp dir (one per test name: the tests run in
/// parallel and each removes its directory), loads it and removes it.
fn load_text(name: &str, text: &str) -> (PathBuf, Result<MachineData, MachineDataError>) {
    let dir = std::env::temp_dir().join(format!("rsm-machine-data-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join(format!("{name}.json"));
    std::fs::write(&path, text).expect("write corrupted copy");
    let result = MachineData::load(&path);
    // Clean up.
    let _ = std::fs::remove_file(&path);
    let _ = std::fs::remove_dir(&dir);
    (path, result)
}

/// Loads a copy of the shipped file modified by `edit`.
fn load_edited(
    name: &str,
    edit: impl FnOnce(&mut Value),
) -> Result<(PathBuf, Result<MachineData, MachineDataError>), Box<dyn std::error::Error>> {
    let mut json = shipped_json()?;
    edit(&mut json);
    Ok(load_text(name, &serde_json::to_string(&json)?))
}

/// The corrupted copy fails validation at `field` for `problem`, and the message starts
/// with the file name and names the field.
fn expect_invalid(
    name: &str,
    edit: impl FnOnce(&mut Value),
    field: &str,
    check: impl Fn(&Problem) -> bool,
) -> TestResult {
    let (path, result) = load_edited(name, edit)?;
    match result {
        Err(MachineDataError::Invalid { path: p, invalid }) => {
            assert_eq!(p, path);
            assert_eq!(invalid.field, field);
            assert!(check(&invalid.problem), "{name}: {:?}", invalid.problem);
            let message = MachineDataError::Invalid {
                path: p,
                invalid: invalid.clone(),
            }
            .to_string();
            assert!(
                message.starts_with(&format!("{}: {field}: ", path.display())),
                "{message}"
            );
        }
        other => panic!("{name}: expected Invalid at {field}, got {other:?}"),
    }
    Ok(())
}

fn expect_parse_error(
    name: &str,
    edit: impl FnOnce(&mut Value),
    field: &str,
    word: &str,
) -> TestResult {
    let (path, result) = load_edited(name, edit)?;
    match result {
        Err(err @ MachineDataError::Parse { .. }) => {
            let message = err.to_string();
            let MachineDataError::Parse { field: f, .. } = &err else {
                unreachable!()
            };
            assert_eq!(f, field, "{message}");
            assert!(
                message.starts_with(&path.display().to_string()),
                "{message}"
            );
            assert!(message.contains(word), "{message}");
        }
        other => panic!("{name}: expected a parse error at {field}, got {other:?}"),
    }
    Ok(())
}

fn set(json: &mut Value, pointer: &str, value: Value) {
    *json
        .pointer_mut(pointer)
        .expect("pointer into the shipped file") = value;
}

#[test]
fn shipped_file_loads_with_expected_contents() -> TestResult {
    let data = MachineData::load(shipped_path())?;
    assert_eq!(data.rsm.pole_pairs, 2);
    assert_eq!(data.rsm.stator_resistance_ohm, 0.45);
    assert_eq!(data.rsm.stator_resistance_ohm_paper_table, 0.4);
    assert_eq!(data.test_bench.dc_link_voltage_v, 556.0);
    assert_eq!(data.fem.i_d_a.len(), 21);
    assert_eq!(data.fem.i_q_a.len(), 21);
    assert_eq!((data.fem.i_d_a[0], data.fem.i_d_a[20]), (-40.0, 40.0));
    assert_eq!(data.fem.psi_d_wb.len(), 21);
    assert!(data.fem.psi_d_wb.iter().all(|row| row.len() == 21));
    assert_eq!(data.rsm.friction_nm.len(), 320);
    assert!(data.paper_controller_settings.is_some());
    Ok(())
}

#[test]
fn missing_file_names_the_file() {
    let path = Path::new("/nonexistent/rsm_fem.json");
    let err = MachineData::load(path).expect_err("missing file");
    assert!(matches!(err, MachineDataError::Read { .. }));
    assert!(
        err.to_string()
            .starts_with("/nonexistent/rsm_fem.json: cannot read")
    );
}

#[test]
fn malformed_json_is_a_parse_error() {
    let (path, result) = load_text("malformed", "{\"rsm\": {");
    let err = result.expect_err("malformed");
    assert!(matches!(err, MachineDataError::Parse { .. }), "{err:?}");
    assert!(err.to_string().starts_with(&path.display().to_string()));
}

#[test]
fn trailing_garbage_is_a_parse_error() -> TestResult {
    let text = format!("{} x", serde_json::to_string(&shipped_json()?)?);
    let (_, result) = load_text("trailing", &text);
    assert!(matches!(
        result,
        Err(MachineDataError::Parse { ref field, .. }) if field == "(top level)"
    ));
    Ok(())
}

#[test]
fn missing_required_field_names_section_and_field() -> TestResult {
    expect_parse_error(
        "missing_resistance",
        |j| {
            j["rsm"]
                .as_object_mut()
                .expect("rsm object")
                .remove("stator_resistance_ohm");
        },
        "rsm",
        "missing field `stator_resistance_ohm`",
    )?;
    expect_parse_error(
        "missing_section",
        |j| {
            j.as_object_mut().expect("root object").remove("shaft");
        },
        "(top level)",
        "missing field `shaft`",
    )
}

#[test]
fn unknown_field_is_rejected() -> TestResult {
    expect_parse_error(
        "unknown_field",
        |j| {
            j["test_bench"]
                .as_object_mut()
                .expect("test_bench object")
                .insert("dc_link_voltag_v".to_owned(), Value::from(1.0));
        },
        "test_bench.dc_link_voltag_v",
        "unknown field",
    )
}

#[test]
fn wrong_type_names_the_entry() -> TestResult {
    expect_parse_error(
        "wrong_type",
        |j| set(j, "/fem/psi_d_wb/3/7", Value::from("x")),
        "fem.psi_d_wb[3][7]",
        "invalid type",
    )
}

/// JSON has no NaN; an overflowing literal is the only way to write a non-finite value in
/// the file, and the parser rejects it at the entry.
#[test]
fn overflowing_number_in_file_names_the_entry() -> TestResult {
    let mut json = shipped_json()?;
    set(&mut json, "/fem/psi_d_wb/3/7", Value::from(123456.0));
    let text = serde_json::to_string(&json)?.replace("123456.0", "1e999");
    let (_, result) = load_text("overflow", &text);
    assert!(
        matches!(result, Err(MachineDataError::Parse { ref field, .. }) if field == "fem.psi_d_wb[3][7]"),
        "{result:?}"
    );
    Ok(())
}

/// Non-finite values built in code are caught by `validate` (the loader's rules).
#[test]
fn non_finite_table_entry_is_named() -> TestResult {
    let mut data = MachineData::load(shipped_path())?;
    data.fem.psi_d_wb[3][7] = f64::NAN;
    let invalid = data.validate().expect_err("NaN entry");
    assert_eq!(invalid.field, "fem.psi_d_wb[3][7]");
    assert_eq!(invalid.problem, Problem::NotFinite);
    assert_eq!(invalid.to_string(), "fem.psi_d_wb[3][7]: not finite");
    let mut data = MachineData::load(shipped_path())?;
    data.rsm.rotor_inertia_kg_m2 = f64::INFINITY;
    assert_eq!(
        data.validate().expect_err("inf").field,
        "rsm.rotor_inertia_kg_m2"
    );
    Ok(())
}

#[test]
fn grid_not_strictly_increasing() -> TestResult {
    expect_invalid(
        "grid_repeat",
        |j| set(j, "/fem/i_d_a/5", Value::from(-24.0)),
        "fem.i_d_a[5]",
        |p| matches!(p, Problem::NotIncreasing { previous, value } if *previous == -24.0 && *value == -24.0),
    )?;
    expect_invalid(
        "grid_decreasing",
        |j| set(j, "/fem/i_q_a/20", Value::from(30.0)),
        "fem.i_q_a[20]",
        |p| matches!(p, Problem::NotIncreasing { .. }),
    )
}

#[test]
fn grid_too_short() -> TestResult {
    expect_invalid(
        "grid_short",
        |j| set(j, "/fem/i_d_a", Value::from(vec![0.0])),
        "fem.i_d_a",
        |p| matches!(p, Problem::TooShort { len: 1, min: 2 }),
    )
}

#[test]
fn table_with_missing_row() -> TestResult {
    expect_invalid(
        "missing_row",
        |j| {
            j["fem"]["psi_q_wb"].as_array_mut().expect("table").pop();
        },
        "fem.psi_q_wb",
        |p| matches!(p, Problem::LengthMismatch { len: 20, expected: 21, of } if *of == "fem.i_q_a"),
    )
}

#[test]
fn table_with_short_row() -> TestResult {
    expect_invalid(
        "short_row",
        |j| {
            j["fem"]["torque_nm"][4].as_array_mut().expect("row").pop();
        },
        "fem.torque_nm[4]",
        |p| matches!(p, Problem::LengthMismatch { len: 20, expected: 21, of } if *of == "fem.i_d_a"),
    )
}

/// A flux entry changed by 1e-6 Wb breaks eq. 2 at that point by 3 |i_q| 1e-6 N*m
/// (> 1e-6 for |i_q| = 32 A); the torque entry is named.
#[test]
fn torque_inconsistent_with_eq2() -> TestResult {
    let data = MachineData::load(shipped_path())?;
    let original = data.fem.psi_d_wb[18][3];
    expect_invalid(
        "torque_eq2",
        |j| set(j, "/fem/psi_d_wb/18/3", Value::from(original + 1e-6)),
        "fem.torque_nm[18][3]",
        |p| matches!(p, Problem::TorqueMismatch { .. }),
    )?;
    // Within the tolerance passes: 1e-8 Wb at i_q = 32 A is 1e-6 * 0.96 N*m.
    let (_, result) = load_edited("torque_eq2_small", |j| {
        set(j, "/fem/psi_d_wb/18/3", Value::from(original + 1e-8))
    })?;
    result?;
    Ok(())
}

#[test]
fn non_positive_parameters() -> TestResult {
    for (name, pointer, field) in [
        (
            "rs_zero",
            "/rsm/stator_resistance_ohm",
            "rsm.stator_resistance_ohm",
        ),
        (
            "inertia_neg",
            "/rsm/rotor_inertia_kg_m2",
            "rsm.rotor_inertia_kg_m2",
        ),
        (
            "load_rs",
            "/pmsm_load_machine/stator_resistance_ohm",
            "pmsm_load_machine.stator_resistance_ohm",
        ),
        (
            "load_inertia",
            "/pmsm_load_machine/rotor_inertia_kg_m2",
            "pmsm_load_machine.rotor_inertia_kg_m2",
        ),
        (
            "shaft_inertia",
            "/shaft/total_inertia_kg_m2",
            "shaft.total_inertia_kg_m2",
        ),
        (
            "udc",
            "/test_bench/dc_link_voltage_v",
            "test_bench.dc_link_voltage_v",
        ),
        (
            "ts",
            "/test_bench/sampling_time_s",
            "test_bench.sampling_time_s",
        ),
    ] {
        expect_invalid(
            name,
            |j| set(j, pointer, Value::from(-0.5)),
            field,
            |p| matches!(p, Problem::NotPositive { value } if *value == -0.5),
        )?;
    }
    expect_invalid(
        "pole_pairs_zero",
        |j| set(j, "/rsm/pole_pairs", Value::from(0)),
        "rsm.pole_pairs",
        |p| matches!(p, Problem::NotPositive { .. }),
    )
}

#[test]
fn friction_tables() -> TestResult {
    expect_invalid(
        "friction_length",
        |j| {
            j["rsm"]["friction_nm"]
                .as_array_mut()
                .expect("friction")
                .pop();
        },
        "rsm.friction_nm",
        |p| matches!(p, Problem::LengthMismatch { len: 319, expected: 320, of } if *of == "rsm.friction_speed_rad_s"),
    )?;
    expect_invalid(
        "friction_speeds",
        |j| {
            set(
                j,
                "/shaft/coupled_friction_speed_rad_s/10",
                Value::from(-200.0),
            )
        },
        "shaft.coupled_friction_speed_rad_s[10]",
        |p| matches!(p, Problem::NotIncreasing { .. }),
    )?;
    // Speed -160 rad/s with +0.7 N*m: the table's convention is friction * speed >= 0.
    expect_invalid(
        "friction_sign",
        |j| set(j, "/rsm/friction_nm/0", Value::from(0.7)),
        "rsm.friction_nm[0]",
        |p| matches!(p, Problem::FrictionSign { speed_rad_s, .. } if *speed_rad_s == -160.0),
    )
}
