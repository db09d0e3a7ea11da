//! `rsm-hil speed-limit`: the voltage-limited speed of the MTPA point of a torque
//! (paper eqs. 19-20).

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use rsm_machine::fem::{FemFluxMap, Interpolation, MachineData};
use rsm_machine::mtpa::mtpa_point;
use rsm_machine::speed_limit::speed_limit;
use serde::Serialize;

use super::error::parse_positive;

/// Arguments of `rsm-hil speed-limit` (the help text is the subcommand's doc in
/// `main.rs`).
#[derive(Debug, Args)]
pub struct SpeedLimitArgs {
    /// Torque in N*m (negative for generating).
    #[arg(long = "torque", value_name = "NM", allow_negative_numbers = true, value_parser = parse_finite)]
    pub torque_nm: f64,
    /// DC-link voltage u_dc in V [default: test_bench.dc_link_voltage_v of the machine
    /// file, 556 V].
    #[arg(long = "udc", value_name = "V", value_parser = parse_positive)]
    pub u_dc_v: Option<f64>,
    /// Stator resistance R_s in Ohm [default: rsm.stator_resistance_ohm of the machine
    /// file, 0.45 Ohm, the value of the paper's calculation; Table I lists 0.4].
    #[arg(long = "rs", value_name = "OHM", value_parser = parse_non_negative)]
    pub stator_resistance_ohm: Option<f64>,
    /// Machine data file with the FEM flux maps (a relative path is taken from the working
    /// directory).
    #[arg(long, value_name = "FILE", default_value = "config/rsm_fem.json")]
    pub machine: PathBuf,
    /// Print only {"torque_nm", "i_d_a", "i_q_a", "psi_d_wb", "psi_q_wb",
    /// "omega_el_rad_s", "omega_m_rad_s"} as JSON (SI units).
    #[arg(long)]
    pub json: bool,
}

/// The `--json` output, exactly these keys.
#[derive(Debug, Serialize)]
struct JsonReport {
    torque_nm: f64,
    i_d_a: f64,
    i_q_a: f64,
    psi_d_wb: f64,
    psi_q_wb: f64,
    omega_el_rad_s: f64,
    omega_m_rad_s: f64,
}

/// Runs `rsm-hil speed-limit`.
pub fn run(args: SpeedLimitArgs) -> anyhow::Result<()> {
    let data = MachineData::load(&args.machine)?;
    let map = FemFluxMap::from_machine_data(&data, Interpolation::Hermite);
    let pole_pairs = f64::from(data.rsm.pole_pairs);
    let u_dc_v = args.u_dc_v.unwrap_or(data.test_bench.dc_link_voltage_v);
    let r_s = args
        .stator_resistance_ohm
        .unwrap_or(data.rsm.stator_resistance_ohm);
    let point = mtpa_point(&map, pole_pairs, args.torque_nm).with_context(|| {
        format!(
            "{}: MTPA point of {} N*m",
            args.machine.display(),
            args.torque_nm
        )
    })?;
    let limit = speed_limit(&point.i_dq_a(), &point.psi_dq_wb(), u_dc_v, r_s, pole_pairs)
        .with_context(|| format!("speed limit of the {} N*m MTPA point", args.torque_nm))?;
    if args.json {
        let report = JsonReport {
            torque_nm: point.torque_nm,
            i_d_a: point.i_d_a,
            i_q_a: point.i_q_a,
            psi_d_wb: point.psi_d_wb,
            psi_q_wb: point.psi_q_wb,
            omega_el_rad_s: limit.omega_el_rad_s,
            omega_m_rad_s: limit.omega_m_rad_s,
        };
        println!(
            "{}",
            serde_json::to_string(&report).context("cannot serialise the report")?
        );
    } else {
        println!(
            "MTPA point of {} N*m on {} (smooth FEM map): i = ({:.4}, {:.4}) A, |i| = {:.4} A, psi = ({:.5}, {:.5}) Wb",
            point.torque_nm,
            args.machine.display(),
            point.i_d_a,
            point.i_q_a,
            point.i_dq_a().norm(),
            point.psi_d_wb,
            point.psi_q_wb
        );
        println!(
            "voltage limit u_dc/sqrt(3) = {:.3} V (u_dc = {u_dc_v} V), R_s = {r_s} Ohm, n_p = {}",
            u_dc_v / 3f64.sqrt(),
            data.rsm.pole_pairs
        );
        println!(
            "speed limit (eqs. 19-20): omega_el = {:.4} rad/s, omega_m* = {:.4} rad/s",
            limit.omega_el_rad_s, limit.omega_m_rad_s
        );
    }
    Ok(())
}

fn parse_finite(text: &str) -> Result<f64, String> {
    let value: f64 = text.parse().map_err(|err| format!("{err}"))?;
    if !value.is_finite() {
        return Err(format!("must be finite, got {value}"));
    }
    Ok(value)
}

fn parse_non_negative(text: &str) -> Result<f64, String> {
    let value = parse_finite(text)?;
    if value < 0.0 {
        return Err(format!("must be >= 0, got {value}"));
    }
    Ok(value)
}
