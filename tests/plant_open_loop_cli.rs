//! `rsm-hil plant open-loop` end to end (issue 3 point 8): the 58 N*m operating point from a
//! voltage ramp (the check in plant-sim/README.md: the steady state of the ideal source is
//! the solution of R i + omega J Psi(i) = u), the CSV columns and rows, `--free-shaft`, and
//! every kind of bad input as a clear error naming the file and line, exit code 2.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

use nalgebra::{Matrix2, Vector2};
use rsm_config::{Config, FluxInterpolation};
use rsm_machine::fem::{FemFluxMap, Interpolation, MachineData};
use rsm_machine::flux_model::{FluxModel, torque_gradient_nm_per_a, torque_nm};
use rsm_machine::mtpa::mtpa_point;

/// The torque of the operating point in N*m.
const TORQUE_NM: f64 = 58.0;
/// The speed of the operating point in rad/s.
const SPEED_RAD_S: f64 = 157.0;

/// The operating point, derived from the machine data: the current `i = MTPA(58 N*m)` on
/// the C1-smooth FEM map (where the MTPA is stationary; the controller's table and the
/// README use it), and the voltage whose steady state it is on the plant's FEM map (the
/// interpolation of `config/default.toml`, which `plant open-loop` uses),
/// `u = R_s i + omega_el J Psi(i)` at 157 rad/s with the plant's R_s.
struct OperatingPoint {
    i_dq_a: Vector2<f64>,
    u_dq_v: Vector2<f64>,
    /// The torque at `i` on the smooth map (58 N*m).
    mtpa_torque_nm: f64,
    /// The plant's torque at `i` (eq. 2 on its map).
    torque_nm: f64,
    /// |grad T| at `i` in N*m/A.
    torque_gradient_nm_per_a: f64,
}

fn operating_point() -> &'static OperatingPoint {
    static POINT: OnceLock<OperatingPoint> = OnceLock::new();
    POINT.get_or_init(|| {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        let config = Config::load(root.join("config/default.toml")).expect("default config");
        let machine = MachineData::load(&config.machine.data_file).expect("machine data");
        let interpolation = match config.plant.flux_interpolation {
            FluxInterpolation::Bilinear => Interpolation::Bilinear,
            FluxInterpolation::Smooth => Interpolation::Hermite,
        };
        let map = FemFluxMap::from_machine_data(&machine, interpolation);
        let smooth = FemFluxMap::from_machine_data(&machine, Interpolation::Hermite);
        let pole_pairs = f64::from(machine.rsm.pole_pairs);
        let i = mtpa_point(&smooth, pole_pairs, TORQUE_NM)
            .expect("MTPA(58 N*m)")
            .i_dq_a();
        let (psi, jacobian) = map.psi_and_jacobian(&i);
        let j = Matrix2::new(0.0, -1.0, 1.0, 0.0);
        let omega_el = pole_pairs * SPEED_RAD_S;
        OperatingPoint {
            i_dq_a: i,
            u_dq_v: machine.rsm.stator_resistance_ohm * i + omega_el * (j * psi),
            mtpa_torque_nm: torque_nm(pole_pairs, &i, &smooth.psi_dq_wb(&i)),
            torque_nm: torque_nm(pole_pairs, &i, &psi),
            torque_gradient_nm_per_a: torque_gradient_nm_per_a(pole_pairs, &i, &psi, &jacobian)
                .norm(),
        }
    })
}

fn scratch(name: &str) -> PathBuf {
    rsm_test_support::scratch_dir(&format!("rsm-hil-open-loop-{name}"))
}

fn open_loop(input: &Path, extra: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_rsm-hil"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(["plant", "open-loop", "--input"])
        .arg(input)
        .args(extra)
        .output()
        .expect("rsm-hil plant open-loop")
}

/// The ramp of the README: 0 to the operating point's voltage over 0.2 s, then held (at
/// full precision) until `end_s`.
fn ramp_csv(end_s: f64) -> String {
    let u = operating_point().u_dq_v;
    let mut text = String::from("t_s,u_d_v,u_q_v\n");
    for k in 0..=100 {
        let share = f64::from(k) / 100.0;
        text += &format!(
            "{:.3},{:.6},{:.6}\n",
            f64::from(k) * 0.002,
            u.x * share,
            u.y * share
        );
    }
    text += &format!("{end_s},{},{}\n", u.x, u.y);
    text
}

fn rows(output: &Output) -> Vec<Vec<f64>> {
    String::from_utf8_lossy(&output.stdout)
        .lines()
        .skip(1)
        .map(|line| {
            line.split(',')
                .map(|v| v.parse().expect("a number"))
                .collect()
        })
        .collect()
}

#[test]
fn the_ideal_source_reaches_the_58_nm_operating_point() {
    let dir = scratch("ideal");
    let input = dir.join("ramp.csv");
    std::fs::write(&input, ramp_csv(3.0)).expect("input");
    let output = open_loop(&input, &["--speed", "157", "--dt-out", "0.25"]);
    assert_eq!(
        output.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert_eq!(
        stdout.lines().next(),
        Some("t_s,i_d_a,i_q_a,psi_d_wb,psi_q_wb,torque_nm,omega_m_rad_s,u_dc_v")
    );
    let rows = rows(&output);
    // t = 0, 0.25, ..., 3.0.
    assert_eq!(rows.len(), 13);
    assert!(rows.iter().all(|r| r.len() == 8));
    assert_eq!(rows[0][0], 0.0);
    let last = &rows[12];
    assert!((last[0] - 3.0).abs() < 1e-9);
    // The steady state is the FEM-map solution at MTPA(58 N*m) (the held voltage is printed
    // at full precision; the CSV's current to 1e-3 A at the least), with the plant map's
    // torque there (58 N*m on the smooth map, 0.27 % less on the bilinear one).
    let point = operating_point();
    eprintln!(
        "MTPA(58 N*m) = {:?} A, u = {:?} V, plant torque there {} N*m; last row {last:?}",
        point.i_dq_a, point.u_dq_v, point.torque_nm
    );
    assert!(
        (point.mtpa_torque_nm - TORQUE_NM).abs() < 1e-6,
        "{}",
        point.mtpa_torque_nm
    );
    assert!((last[1] - point.i_dq_a.x).abs() < 1e-3, "i_d {}", last[1]);
    assert!((last[2] - point.i_dq_a.y).abs() < 1e-3, "i_q {}", last[2]);
    let torque_bound_nm = point.torque_gradient_nm_per_a * 1e-3 * 2.0_f64.sqrt();
    assert!(
        (last[5] - point.torque_nm).abs() < torque_bound_nm,
        "torque {} N*m, bound {torque_bound_nm} N*m",
        last[5]
    );
    assert_eq!(last[6], SPEED_RAD_S);
}

/// With `--free-shaft` the load machine holds the speed: with its torque feed-forward on
/// (a configuration next to the input whose paths point at the project's `config/`; the
/// authors' speed loop alone, the default, lets the 58 N*m take the shaft to about 169 rad/s,
/// see `plant-sim/tests/torque_feedforward.rs`).
#[test]
fn a_free_shaft_is_spun_up_and_held_by_the_load_machine() {
    let dir = scratch("free");
    let input = dir.join("ramp.csv");
    std::fs::write(&input, ramp_csv(0.5)).expect("input");
    let config_dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("config");
    let default = std::fs::read_to_string(config_dir.join("default.toml")).expect("default.toml");
    let mut config_text = default.clone();
    for (from, to) in [
        (
            "torque_feedforward = false",
            "torque_feedforward = true".to_owned(),
        ),
        (
            "data_file = \"rsm_fem.json\"",
            format!("data_file = {:?}", config_dir.join("rsm_fem.json")),
        ),
        (
            "flux_fit_file = \"greybox_fit.toml\"",
            format!("flux_fit_file = {:?}", config_dir.join("greybox_fit.toml")),
        ),
        (
            "scenarios_directory = \"scenarios\"",
            format!("scenarios_directory = {:?}", config_dir.join("scenarios")),
        ),
    ] {
        assert!(config_text.contains(from), "default.toml has `{from}`");
        config_text = config_text.replace(from, &to);
    }
    let config = dir.join("feedforward.toml");
    std::fs::write(&config, config_text).expect("config");
    let config_arg = config.to_string_lossy().into_owned();
    let output = open_loop(
        &input,
        &[
            "--config",
            &config_arg,
            "--speed",
            "157",
            "--free-shaft",
            "--dt-out",
            "0.05",
        ],
    );
    assert_eq!(
        output.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let rows = rows(&output);
    assert_eq!(rows.len(), 11);
    // One row per --dt-out from 0, the times as the decimals they are.
    for (k, row) in rows.iter().enumerate() {
        let t: f64 = format!("{:.2}", 0.05 * k as f64).parse().expect("a time");
        assert_eq!(row[0], t, "row {k}");
    }
    // The default start is from standstill: the load machine's speed loop spins the shaft
    // up to the reference and then holds it against the RSM's torque.
    let speeds: Vec<f64> = rows.iter().map(|r| r[6]).collect();
    assert_eq!(speeds[0], 0.0, "{speeds:?}");
    assert!(
        speeds[5..]
            .iter()
            .all(|&w| (w - 157.0).abs() < 0.01 * 157.0),
        "{speeds:?}"
    );
    assert!(speeds[5..].iter().any(|&w| w != 157.0), "{speeds:?}");
}

/// Each bad input: (file text, what stderr must say).
const BAD_INPUTS: [(&str, &str, &str); 6] = [
    ("empty", "", "input.csv"),
    ("missing column", "t_s,u_d_v\n0,1\n", "u_q_v"),
    ("no rows", "t_s,u_d_v,u_q_v\n", "no command rows"),
    (
        "not a number",
        "t_s,u_d_v,u_q_v\n0,1,2\n0.1,x,2\n",
        "line 3",
    ),
    ("NaN", "t_s,u_d_v,u_q_v\n0,1,2\n0.1,NaN,2\n", "line 3"),
    (
        "non-monotone time",
        "t_s,u_d_v,u_q_v\n0,1,2\n0.2,1,2\n0.1,1,2\n",
        "line 4",
    ),
];

#[test]
fn bad_input_is_a_clear_error_with_its_line() {
    let dir = scratch("bad");
    for (case, text, says) in BAD_INPUTS {
        let input = dir.join("input.csv");
        std::fs::write(&input, text).expect("input");
        let output = open_loop(&input, &[]);
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert_eq!(output.status.code(), Some(2), "{case}: {stderr}");
        assert!(
            stderr.contains("input.csv") && stderr.contains(says),
            "{case}: {stderr}"
        );
        assert!(output.stdout.is_empty(), "{case}: no partial output");
    }
    let missing = open_loop(&dir.join("no-such.csv"), &[]);
    let stderr = String::from_utf8_lossy(&missing.stderr);
    assert_ne!(missing.status.code(), Some(0));
    assert!(stderr.contains("no-such.csv"), "{stderr}");
    let bad_speed = open_loop(&dir.join("input.csv"), &["--speed", "nan"]);
    assert_eq!(bad_speed.status.code(), Some(2));
}
