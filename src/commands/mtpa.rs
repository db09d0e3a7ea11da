//! `rsm-hil mtpa`: the maximum-torque-per-ampere table on the FEM flux map.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use rsm_machine::fem::{FemFluxMap, Interpolation, MachineData};
use rsm_machine::mtpa::{MtpaPoint, MtpaTable};
use serde::Serialize;

use super::error::parse_positive;

/// Arguments of `rsm-hil mtpa` (the help text is the subcommand's doc in `main.rs`).
#[derive(Debug, Args)]
pub struct MtpaArgs {
    /// Number of table points (at least 2; an odd count contains 0 N*m).
    #[arg(long, value_name = "N", default_value_t = MtpaTable::DEFAULT_POINTS,
          value_parser = parse_points)]
    pub points: usize,
    /// Largest torque of the table in N*m; the table spans [-NM, NM] (the authors' LUT
    /// spans ±72.21 N*m).
    #[arg(long = "max-torque", value_name = "NM",
          default_value_t = MtpaTable::DEFAULT_MAX_TORQUE_NM, value_parser = parse_positive)]
    pub max_torque_nm: f64,
    /// Machine data file with the FEM flux maps (a relative path is taken from the working
    /// directory).
    #[arg(long, value_name = "FILE", default_value = "config/rsm_fem.json")]
    pub machine: PathBuf,
    /// Print only {"points": [{"torque_nm", "i_d_a", "i_q_a", "psi_d_wb", "psi_q_wb"}, ...]}
    /// as JSON (SI units: N*m, A, Wb).
    #[arg(long)]
    pub json: bool,
}

/// The `--json` output, exactly this key.
#[derive(Debug, Serialize)]
struct JsonTable<'a> {
    points: &'a [MtpaPoint],
}

/// Runs `rsm-hil mtpa`.
pub fn run(args: MtpaArgs) -> anyhow::Result<()> {
    let data = MachineData::load(&args.machine)?;
    let map = FemFluxMap::from_machine_data(&data, Interpolation::Hermite);
    let pole_pairs = f64::from(data.rsm.pole_pairs);
    let table = MtpaTable::compute(&map, pole_pairs, args.points, args.max_torque_nm)
        .with_context(|| format!("{}: MTPA table", args.machine.display()))?;
    if args.json {
        let json = JsonTable {
            points: table.points(),
        };
        println!(
            "{}",
            serde_json::to_string(&json).context("cannot serialise the MTPA table")?
        );
    } else {
        println!(
            "MTPA table of {} (smooth bicubic Hermite FEM map, n_p = {}): {} points over ±{} N*m",
            args.machine.display(),
            data.rsm.pole_pairs,
            table.points().len(),
            table.max_torque_nm()
        );
        println!(
            "{:>12} {:>10} {:>10} {:>10} {:>10} {:>10}",
            "torque N*m", "i_d A", "i_q A", "|i| A", "psi_d Wb", "psi_q Wb"
        );
        for p in table.points() {
            println!(
                "{:>12.4} {:>10.4} {:>10.4} {:>10.4} {:>10.5} {:>10.5}",
                p.torque_nm,
                p.i_d_a,
                p.i_q_a,
                p.i_dq_a().norm(),
                p.psi_d_wb,
                p.psi_q_wb
            );
        }
    }
    Ok(())
}

fn parse_points(text: &str) -> Result<usize, String> {
    let points: usize = text.parse().map_err(|err| format!("{err}"))?;
    if points < 2 {
        return Err(format!("at least 2 points needed, got {points}"));
    }
    Ok(points)
}
