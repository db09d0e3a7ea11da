//! Each class of configuration error names the file, the full dotted key and the reason.

mod common;

use common::{TestDir, assert_contains_all, load_error};
use rsm_config::{Config, ConfigError};

#[test]
fn unknown_top_level_key() {
    let dir = TestDir::with_data_files("unknown-top");
    let message = load_error(&dir, "x.toml", "[machine]\n\nplantt = 1\n");
    assert_contains_all(
        &message,
        &["x.toml", "line 3, column 1", "plantt", "unknown field"],
    );
}

#[test]
fn unknown_table() {
    let dir = TestDir::with_data_files("unknown-table");
    let message = load_error(&dir, "x.toml", "[plant.dclink]\nideal = true\n");
    assert_contains_all(&message, &["x.toml", "plant.dclink", "unknown field"]);
}

#[test]
fn unknown_nested_key() {
    let dir = TestDir::with_data_files("unknown-nested");
    let message = load_error(&dir, "x.toml", "[plant.dc_link]\ncapacitance_uf = 1100\n");
    assert_contains_all(
        &message,
        &[
            "x.toml",
            "line 2",
            "plant.dc_link.capacitance_uf",
            "unknown field",
        ],
    );
}

#[test]
fn wrong_type() {
    let dir = TestDir::with_data_files("wrong-type");
    let message = load_error(
        &dir,
        "x.toml",
        "[controller.nmpc]\nhorizon_s = \"3.2 ms\"\n",
    );
    assert_contains_all(
        &message,
        &[
            "x.toml",
            "line 2",
            "controller.nmpc.horizon_s",
            "invalid type",
        ],
    );
    let message = load_error(&dir, "y.toml", "plant = 3\n");
    assert_contains_all(&message, &["y.toml", "plant", "expected a table"]);
}

#[test]
fn wrong_array_length() {
    let dir = TestDir::with_data_files("array-length");
    let message = load_error(
        &dir,
        "x.toml",
        "[controller.ekf]\nmeasurement_noise_diag = [2.0]\n",
    );
    assert_contains_all(
        &message,
        &["x.toml", "controller.ekf.measurement_noise_diag", "length"],
    );
}

#[test]
fn enum_variants_are_lowercase() {
    let dir = TestDir::with_data_files("enum-case");
    let message = load_error(&dir, "x.toml", "[controller]\nkind = \"NMPC\"\n");
    assert_contains_all(
        &message,
        &[
            "x.toml",
            "controller.kind",
            "unknown variant `NMPC`",
            "`nmpc`",
        ],
    );
}

#[test]
fn unknown_integrator() {
    let dir = TestDir::with_data_files("integrator");
    let message = load_error(&dir, "x.toml", "[plant]\nintegrator = \"euler\"\n");
    assert_contains_all(
        &message,
        &[
            "x.toml",
            "line 2",
            "plant.integrator",
            "unknown variant `euler`",
            "`bogacki_shampine`",
            "`rk4`",
        ],
    );
}

#[test]
fn negative_resistance() {
    let dir = TestDir::with_data_files("negative-resistance");
    let message = load_error(
        &dir,
        "x.toml",
        "[controller.model]\nstator_resistance_ohm = -0.4\n",
    );
    assert_contains_all(
        &message,
        &["x.toml: controller.model.stator_resistance_ohm = -0.4: must be > 0"],
    );
}

#[test]
fn zero_capacitance() {
    let dir = TestDir::with_data_files("zero-capacitance");
    let message = load_error(&dir, "x.toml", "[plant.dc_link]\ncapacitance_f = 0\n");
    assert_contains_all(
        &message,
        &["x.toml: plant.dc_link.capacitance_f = 0: must be > 0"],
    );
}

#[test]
fn nan_and_infinity() {
    let dir = TestDir::with_data_files("nan");
    let message = load_error(&dir, "x.toml", "[plant]\ninternal_step_s = nan\n");
    assert_contains_all(
        &message,
        &["x.toml: plant.internal_step_s = nan: must be a finite number"],
    );
    let message = load_error(
        &dir,
        "y.toml",
        "[controller.ekf]\nprocess_noise_diag = [1e-2, 1e-2, inf, 1e4]\n",
    );
    assert_contains_all(
        &message,
        &["y.toml: controller.ekf.process_noise_diag[2] = inf: must be a finite number"],
    );
    let message = load_error(
        &dir,
        "z.toml",
        "[plant.sensors]\ncurrent_offset_a = [0, -nan, 0]\n",
    );
    assert_contains_all(
        &message,
        &["z.toml: plant.sensors.current_offset_a[1] = nan: must be a finite number"],
    );
}

#[test]
fn out_of_range_integers() {
    let dir = TestDir::with_data_files("int-range");
    for value in [0, 21] {
        let message = load_error(
            &dir,
            "x.toml",
            &format!("[controller.nmpc]\nshooting_intervals = {value}\n"),
        );
        assert_contains_all(
            &message,
            &[&format!(
                "x.toml: controller.nmpc.shooting_intervals = {value}: must be in 1..=20"
            )],
        );
    }
    let message = load_error(
        &dir,
        "y.toml",
        "[controller.nmpc]\nshooting_intervals = -1\n",
    );
    assert_contains_all(
        &message,
        &[
            "y.toml",
            "controller.nmpc.shooting_intervals",
            "invalid value",
        ],
    );
    let message = load_error(
        &dir,
        "z.toml",
        "[run.realtime]\nsched_fifo_priority = 100\n",
    );
    assert_contains_all(
        &message,
        &["z.toml: run.realtime.sched_fifo_priority = 100: must be in 0..=99"],
    );
}

#[test]
fn every_problem_is_reported() {
    let dir = TestDir::with_data_files("many");
    let message = load_error(
        &dir,
        "x.toml",
        "[plant.dc_link]\ncapacitance_f = 0\nsource_resistance_ohm = -1\n[run]\nrate_hz = -4000\n",
    );
    assert_contains_all(
        &message,
        &[
            "x.toml: plant.dc_link.capacitance_f = 0: must be > 0",
            "x.toml: plant.dc_link.source_resistance_ohm = -1: must be > 0",
            "x.toml: run.rate_hz = -4000: must be > 0",
        ],
    );
    assert_eq!(message.lines().count(), 3, "{message}");
}

#[test]
fn syntax_error_has_line_and_column() {
    let dir = TestDir::with_data_files("syntax");
    let message = load_error(
        &dir,
        "x.toml",
        "[plant]\nvsi = \"average\"\ndead_time_s = = 1\n",
    );
    assert_contains_all(&message, &["x.toml", "line 3, column", "TOML syntax error"]);
}

#[test]
fn missing_file() {
    let dir = TestDir::new("missing");
    let path = dir.path.join("absent.toml");
    let err = Config::load(&path).expect_err("a missing file must be an error");
    assert!(matches!(err, ConfigError::Read { .. }), "{err:?}");
    assert_contains_all(&err.to_string(), &["absent.toml", "cannot read file"]);
}

#[test]
fn missing_machine_data_file() {
    let dir = TestDir::with_data_files("missing-data");
    let message = load_error(
        &dir,
        "x.toml",
        "[machine]\ndata_file = \"no_such_data.json\"\n",
    );
    assert_contains_all(
        &message,
        &[
            "x.toml: machine.data_file = ",
            "no_such_data.json",
            "cannot read file",
        ],
    );
}

#[test]
fn flux_fit_file_is_required_for_the_nmpc_only() {
    let dir = TestDir::with_data_files("missing-fit");
    let message = load_error(
        &dir,
        "x.toml",
        "[controller.model]\nflux_fit_file = \"absent_fit.toml\"\n",
    );
    assert_contains_all(
        &message,
        &[
            "x.toml: controller.model.flux_fit_file = ",
            "absent_fit.toml",
        ],
    );
    let path = dir.write(
        "y.toml",
        "[controller]\nkind = \"pi\"\n[controller.model]\nflux_fit_file = \"absent_fit.toml\"\n",
    );
    assert!(Config::load(&path).is_ok(), "the PI does not need the fit");
}

#[test]
fn terminal_weight_only_with_explicit_terminal_cost() {
    let dir = TestDir::with_data_files("terminal");
    let message = load_error(
        &dir,
        "x.toml",
        "[controller.nmpc]\nterminal_cost = \"explicit\"\n",
    );
    assert_contains_all(
        &message,
        &["x.toml: controller.nmpc.terminal_weight_flux", "required"],
    );
    let message = load_error(
        &dir,
        "y.toml",
        "[controller.nmpc]\nterminal_weight_flux = 87.0\n",
    );
    assert_contains_all(
        &message,
        &[
            "y.toml: controller.nmpc.terminal_weight_flux = 87",
            "only allowed",
        ],
    );
    let path = dir.write(
        "z.toml",
        "[controller.nmpc]\nterminal_cost = \"explicit\"\nterminal_weight_flux = 87.0\n",
    );
    let config = Config::load(&path).expect("explicit terminal weight is valid");
    assert_eq!(config.controller.nmpc.terminal_weight_flux, Some(87.0));
}

#[test]
fn cross_section_checks() {
    let dir = TestDir::with_data_files("cross");
    let message = load_error(&dir, "x.toml", "[plant]\ninternal_step_s = 3e-5\n");
    assert_contains_all(
        &message,
        &[
            "x.toml: plant.internal_step_s = 0.00003",
            "whole number of steps",
        ],
    );
    let message = load_error(&dir, "y.toml", "[run]\ndeadline_budget_s = 300e-6\n");
    assert_contains_all(
        &message,
        &["y.toml: run.deadline_budget_s = 0.0003", "period"],
    );
    let message = load_error(&dir, "z.toml", "[run.realtime]\nplant_cpus = [1, 0, 1]\n");
    assert_contains_all(
        &message,
        &["z.toml: run.realtime.plant_cpus[2] = 1: is listed twice"],
    );
    // 5 kHz with 1e-5 s steps is 20 steps: valid.
    let path = dir.write(
        "ok.toml",
        "[run]\nrate_hz = 5000.0\ndeadline_budget_s = 200e-6\n",
    );
    assert!(Config::load(&path).is_ok());
}
