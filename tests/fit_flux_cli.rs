//! `rsm-hil fit-flux` end to end: the JSON report, its error bounds, the written parameter
//! file, bad input, and that the shipped `config/greybox_fit.toml` is what the fit produces
//! (a stale file fails here).

use std::path::PathBuf;
use std::process::{Command, Output};

use rsm_machine::greybox::GreyBoxFile;
use serde_json::Value;

type TestResult = Result<(), Box<dyn std::error::Error>>;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn fit_flux(args: &[&str]) -> std::io::Result<Output> {
    Command::new(env!("CARGO_BIN_EXE_rsm-hil"))
        .arg("fit-flux")
        .args(args)
        .current_dir(root())
        .output()
}

/// The `--json` report, checked to have exactly the documented keys.
struct Report {
    theta_d: [f64; 4],
    theta_q: [f64; 4],
    rms_d: f64,
    rms_q: f64,
    max_d: f64,
    max_q: f64,
}

fn numbers(value: &Value, key: &str) -> Result<[f64; 4], String> {
    let list = value[key]
        .as_array()
        .ok_or(format!("{key} is not an array"))?;
    let values: Vec<f64> = list.iter().filter_map(Value::as_f64).collect();
    values
        .try_into()
        .map_err(|v| format!("{key}: {v:?} is not 4 numbers"))
}

fn per_axis(value: &Value, key: &str) -> Result<(f64, f64), String> {
    let object = value[key]
        .as_object()
        .ok_or(format!("{key} is not an object"))?;
    let mut keys: Vec<&String> = object.keys().collect();
    keys.sort();
    if keys != ["d", "q"] {
        return Err(format!("{key} has keys {keys:?}, expected d and q"));
    }
    let get = |axis: &str| {
        object[axis]
            .as_f64()
            .ok_or(format!("{key}.{axis} is not a number"))
    };
    Ok((get("d")?, get("q")?))
}

fn json_report() -> Result<Report, Box<dyn std::error::Error>> {
    let out = fit_flux(&["--json"])?;
    assert!(
        out.status.success(),
        "fit-flux --json failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let value: Value = serde_json::from_slice(&out.stdout)?;
    let mut keys: Vec<&String> = value
        .as_object()
        .ok_or("not a JSON object")?
        .keys()
        .collect();
    keys.sort();
    assert_eq!(keys, ["max_error_wb", "rms_error_wb", "theta_d", "theta_q"]);
    let (rms_d, rms_q) = per_axis(&value, "rms_error_wb")?;
    let (max_d, max_q) = per_axis(&value, "max_error_wb")?;
    Ok(Report {
        theta_d: numbers(&value, "theta_d")?,
        theta_q: numbers(&value, "theta_q")?,
        rms_d,
        rms_q,
        max_d,
        max_q,
    })
}

#[test]
fn json_report_has_the_documented_keys_and_errors_within_bounds() -> TestResult {
    let r = json_report()?;
    // Stated bounds (machine/tests/greybox_fem.rs and the report): RMS 0.025 / 0.040 Wb,
    // max 0.085 / 0.070 Wb; sigma positive; monotone signs.
    assert!(
        r.rms_d < 0.025 && r.max_d < 0.085 && r.rms_d <= r.max_d,
        "d: rms {} max {}",
        r.rms_d,
        r.max_d
    );
    assert!(
        r.rms_q < 0.040 && r.max_q < 0.070 && r.rms_q <= r.max_q,
        "q: rms {} max {}",
        r.rms_q,
        r.max_q
    );
    for theta in [r.theta_d, r.theta_q] {
        assert!(theta.iter().all(|v| v.is_finite() && *v > 0.0), "{theta:?}");
    }
    Ok(())
}

/// Relative agreement demanded between the shipped file and a fresh fit. The fit is
/// bit-deterministic on one machine; across libm implementations the last bits of
/// exp/atan may differ, and along the flattest direction of the cost valley (c0, sigma of
/// the q axis) that moves the optimum by about 1e-10 relative. 1e-8 still catches any
/// change of data, model or algorithm that changes the fit.
const STALE_TOLERANCE: f64 = 1e-8;

fn agree(a: f64, b: f64) -> bool {
    (a - b).abs() <= STALE_TOLERANCE * a.abs().max(b.abs())
}

#[test]
fn shipped_parameter_file_matches_a_fresh_fit() -> TestResult {
    let path = root().join("config/greybox_fit.toml");
    let shipped = GreyBoxFile::load(&path)?;
    let r = json_report()?;
    let hint = "config/greybox_fit.toml is stale: regenerate with `rsm-hil fit-flux --write config/greybox_fit.toml`";
    for (name, file, fresh) in [
        ("theta_d", shipped.theta_d, r.theta_d),
        ("theta_q", shipped.theta_q, r.theta_q),
    ] {
        for p in 0..4 {
            assert!(
                agree(file[p], fresh[p]),
                "{hint}: {name}[{p}] file {} vs fit {}",
                file[p],
                fresh[p]
            );
        }
    }
    for (name, file, fresh) in [
        ("rms_error_wb_d", shipped.rms_error_wb_d, r.rms_d),
        ("rms_error_wb_q", shipped.rms_error_wb_q, r.rms_q),
        ("max_error_wb_d", shipped.max_error_wb_d, r.max_d),
        ("max_error_wb_q", shipped.max_error_wb_q, r.max_q),
    ] {
        let file = file.ok_or(format!("{hint}: {name} missing"))?;
        assert!(
            agree(file, fresh),
            "{hint}: {name} file {file} vs fit {fresh}"
        );
    }
    assert_eq!(shipped.fitted_from.as_deref(), Some("rsm_fem.json"));
    Ok(())
}

#[test]
fn write_produces_a_file_that_loads_back_to_the_reported_values() -> TestResult {
    let dir = rsm_test_support::scratch_dir("rsm-hil-fit-flux");
    let target = dir.join("fit.toml");
    let target_str = target.to_str().ok_or("temp path is not UTF-8")?;
    let out = fit_flux(&["--write", target_str])?;
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout)?;
    for needle in [
        "theta_d = (",
        "theta_q = (",
        "RMS",
        "max |error|",
        "iterations",
        "|dS/dtheta|",
        "active bounds",
        "P-matrix",
        "wrote",
    ] {
        assert!(text.contains(needle), "report lacks {needle:?}:\n{text}");
    }
    let written = GreyBoxFile::load(&target)?;
    let r = json_report()?;
    // Both outputs carry shortest round-trip decimals of the same bits, but serde_json
    // (without its `float_roundtrip` feature) parses them only to within an ulp or so:
    // allow 4 ulp.
    let same = |a: f64, b: f64| (a - b).abs() <= 4.0 * f64::EPSILON * a.abs();
    for (file, json) in [(written.theta_d, r.theta_d), (written.theta_q, r.theta_q)] {
        assert!(
            (0..4).all(|p| same(file[p], json[p])),
            "file {file:?} vs JSON {json:?}"
        );
    }
    for (file, json) in [
        (written.rms_error_wb_d, r.rms_d),
        (written.rms_error_wb_q, r.rms_q),
        (written.max_error_wb_d, r.max_d),
        (written.max_error_wb_q, r.max_q),
    ] {
        assert!(
            file.is_some_and(|f| same(f, json)),
            "file {file:?} vs JSON {json}"
        );
    }
    assert_eq!(written.fitted_from.as_deref(), Some("rsm_fem.json"));
    let header = std::fs::read_to_string(&target)?;
    assert!(
        header.starts_with('#')
            && header.contains("c0, c1, c2, sigma")
            && header.contains("Wb*A, 1/A, H, A")
    );
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

#[test]
fn missing_machine_file_is_bad_input_naming_the_file() -> TestResult {
    let out = fit_flux(&["--machine", "no/such/machine.json", "--json"])?;
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("no/such/machine.json"), "{err}");
    assert!(out.stdout.is_empty());
    Ok(())
}

#[test]
fn help_documents_the_options() -> TestResult {
    let out = fit_flux(&["--help"])?;
    assert!(out.status.success());
    let help = String::from_utf8(out.stdout)?;
    for option in ["--machine", "--write", "--json", "config/rsm_fem.json"] {
        assert!(help.contains(option), "--help lacks {option}:\n{help}");
    }
    Ok(())
}
