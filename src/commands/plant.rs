//! `rsm-hil plant open-loop`: drive the plant emulator with dq voltage commands from a CSV
//! file, for model validation (issue 3 item 8): the arguments and the CSV output of
//! [`rsm_hil::open_loop`], which holds the input format and the driver.
//!
//! Output on stdout: `t_s,i_d_a,i_q_a,psi_d_wb,psi_q_wb,torque_nm,omega_m_rad_s,u_dc_v`,
//! one row per `--dt-out` (default the control period) from t = 0 to the end.

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, Subcommand, ValueEnum};
use rsm_config::{Config, VsiModel};
use rsm_hil::loader::machine_data;
use rsm_hil::open_loop::{Drive, OpenLoop, OpenLoopError, read_commands, run_open_loop};
use rsm_ipc::PlantTruth;
use rsm_plant::ShaftMode;

use super::error::ArgumentError;

/// Subcommands of `rsm-hil plant`.
#[derive(Debug, Subcommand)]
pub enum PlantCommand {
    /// Drive the plant open loop with dq voltage commands from a CSV file.
    ///
    /// The input has the header `t_s,u_d_v,u_q_v`: each command is held from its time until
    /// the next row; the voltage is zero before the first row, and the last row's time ends
    /// the run. `--vsi ideal` applies the dq voltage directly and continuously to the
    /// machine; `average` and `switching` turn it into alpha-beta with the rotor angle at
    /// the middle of each control period and modulate it (SVM, configured inverter model).
    /// The speed is held at `--speed` by an ideal speed source unless `--free-shaft`.
    /// Prints CSV `t_s,i_d_a,i_q_a,psi_d_wb,psi_q_wb,torque_nm,omega_m_rad_s,u_dc_v`, one
    /// row per `--dt-out` from t = 0. Malformed input is an error with its line number
    /// (exit code 2).
    OpenLoop(OpenLoopArgs),
}

/// Inverter between the command and the machine.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum VsiArg {
    /// The dq voltage directly, continuously (no inverter).
    Ideal,
    /// The average inverter model (period-average voltage of the SVM duty cycles).
    Average,
    /// The switching inverter model (7-segment SVM, exact switching instants).
    Switching,
}

/// Arguments of `rsm-hil plant open-loop`.
#[derive(Debug, Args)]
pub struct OpenLoopArgs {
    /// CSV file with the header `t_s,u_d_v,u_q_v`.
    #[arg(long)]
    pub input: PathBuf,
    /// Run configuration (plant parameters, rate, machine data).
    #[arg(long, default_value = "config/default.toml")]
    pub config: PathBuf,
    /// Inverter model.
    #[arg(long, value_enum, default_value = "ideal")]
    pub vsi: VsiArg,
    /// Mechanical speed in rad/s: held by an ideal speed source, or the load machine's
    /// speed reference with `--free-shaft`.
    #[arg(long, default_value_t = 157.0, allow_negative_numbers = true)]
    pub speed: f64,
    /// Let the load machine and its speed loop turn the shaft instead of an ideal source.
    #[arg(long)]
    pub free_shaft: bool,
    /// Output interval in s (default: the control period; with `average`/`switching` a
    /// whole multiple of it).
    #[arg(long)]
    pub dt_out: Option<f64>,
}

/// One CSV row at the output instant `t_s` (rounded to the ns, so that `n * dt_out` prints as
/// the decimal the user asked for, e.g. 0.15 rather than 0.15000000000000002).
fn write_row(out: &mut String, t_s: f64, truth: &PlantTruth) {
    let t_s = (t_s * 1e9).round() / 1e9;
    // Writing to a String cannot fail.
    let _ = writeln!(
        out,
        "{},{},{},{},{},{},{},{}",
        t_s,
        truth.i_dq_a[0],
        truth.i_dq_a[1],
        truth.psi_dq_wb[0],
        truth.psi_dq_wb[1],
        truth.torque_rsm_nm,
        truth.omega_m_rad_s,
        truth.u_dc_v
    );
}

/// Runs `rsm-hil plant ...`.
pub fn run(command: PlantCommand) -> anyhow::Result<()> {
    match command {
        PlantCommand::OpenLoop(args) => open_loop(&args),
    }
}

fn open_loop(args: &OpenLoopArgs) -> anyhow::Result<()> {
    let mut config = Config::load(&args.config)?;
    let machine = machine_data(&config)?;
    let commands = read_commands(&args.input)?;
    if !args.speed.is_finite() {
        return Err(ArgumentError {
            option: "speed",
            message: format!("{} is not a finite number", args.speed),
        }
        .into());
    }
    let dt_out = args.dt_out.unwrap_or(config.run.period_s());
    if !(dt_out.is_finite() && dt_out > 0.0) {
        return Err(ArgumentError {
            option: "dt-out",
            message: format!("{dt_out} must be a positive number of seconds"),
        }
        .into());
    }
    let drive = match args.vsi {
        VsiArg::Ideal => Drive::Ideal,
        VsiArg::Average => {
            config.plant.vsi = VsiModel::Average;
            Drive::Inverter
        }
        VsiArg::Switching => {
            config.plant.vsi = VsiModel::Switching;
            Drive::Inverter
        }
    };
    let run = OpenLoop {
        commands: &commands,
        drive,
        shaft: if args.free_shaft {
            ShaftMode::LoadMachine
        } else {
            ShaftMode::SpeedSource
        },
        speed_rad_s: args.speed,
        dt_out_s: dt_out,
    };
    let rows = run_open_loop(&config, &machine, &run).map_err(|err| match err {
        OpenLoopError::OutputInterval { dt_out_s, period_s } => ArgumentError {
            option: "dt-out",
            message: format!(
                "{dt_out_s} s must be a whole multiple of the control period {period_s} s \
                 with --vsi average or switching"
            ),
        }
        .into(),
        other => anyhow::Error::from(other),
    })?;
    let mut out = String::new();
    for (t_s, truth) in &rows {
        write_row(&mut out, *t_s, truth);
    }
    let stdout = std::io::stdout();
    let mut lock = stdout.lock();
    lock.write_all(b"t_s,i_d_a,i_q_a,psi_d_wb,psi_q_wb,torque_nm,omega_m_rad_s,u_dc_v\n")
        .and_then(|()| lock.write_all(out.as_bytes()))
        .and_then(|()| lock.flush())
        .context("cannot write to stdout")?;
    Ok(())
}
