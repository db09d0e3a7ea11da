//! `rsm-hil plant open-loop`: drive the plant emulator with dq voltage commands from a CSV
//! file, for model validation (issue 3 item 8).
//!
//! Input: a CSV file with the header `t_s,u_d_v,u_q_v` (columns in any order, no others),
//! one command per row, strictly increasing times from `t_s >= 0`; each command is held
//! from its time until the next row; before the first row the voltage is zero; the last
//! row's time is the end of the run.
//!
//! * `--vsi ideal` (default): the dq voltage is applied directly and continuously to the
//!   RSM, switching exactly at the row times: no modulation, hold or delay.
//! * `--vsi average|switching`: at every control instant `t_k` the command in force is
//!   turned into alpha-beta with the true rotor angle advanced by half a period,
//!   `n_p θ_m(t_k) + ω_el(t_k) T_s/2` (the mean angle of the period it is applied over: the
//!   open-loop driver has no computation delay, so it is applied at once, over period k),
//!   modulated by SVM at the true DC-link voltage (`rsm_inverter::svm_from_alpha_beta`,
//!   limited to the hexagon) and applied by the configured inverter model.
//!
//! The speed is held at `--speed` by an ideal speed source, or with `--free-shaft` the load
//! machine and its speed loop (reference `--speed`) act, starting as `plant.start` says.
//! Output on stdout: `t_s,i_d_a,i_q_a,psi_d_wb,psi_q_wb,torque_nm,omega_m_rad_s,u_dc_v`,
//! one row per `--dt-out` (default the control period) from t = 0 to the end.

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::{Args, Subcommand, ValueEnum};
use nalgebra::Vector2;
use rsm_config::{Config, VsiModel};
use rsm_inverter::{alpha_beta_from_dq, svm_from_alpha_beta};
use rsm_ipc::{Actuation, PlantTruth};
use rsm_machine::fem::MachineData;
use rsm_plant::{Plant, ShaftMode};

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

/// A malformed input file: names the file, the line and the reason.
#[derive(Debug, thiserror::Error)]
#[error("{}: {}{message}", path.display(), line.map_or_else(String::new, |l| format!("line {l}: ")))]
pub struct InputError {
    /// The file.
    pub path: PathBuf,
    /// The line (from 1), if the problem is on one.
    pub line: Option<usize>,
    /// What is wrong.
    pub message: String,
}

/// A bad command-line value (exit code 2).
#[derive(Debug, thiserror::Error)]
#[error("--{option}: {message}")]
pub struct ArgumentError {
    /// The option.
    pub option: &'static str,
    /// What is wrong.
    pub message: String,
}

/// One voltage command.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Command {
    t_s: f64,
    u_dq_v: Vector2<f64>,
}

/// Parses the command file (see the module documentation).
fn parse_commands(path: &Path, text: &str) -> Result<Vec<Command>, InputError> {
    let error = |line: Option<usize>, message: String| InputError {
        path: path.to_path_buf(),
        line,
        message,
    };
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(n, l)| (n + 1, l.trim_end_matches('\r')));
    let (header_line, header) = lines.next().ok_or_else(|| {
        error(
            None,
            "empty file: expected the header t_s,u_d_v,u_q_v".into(),
        )
    })?;
    let names: Vec<&str> = header.split(',').map(str::trim).collect();
    let column = |name: &str| {
        names.iter().position(|n| *n == name).ok_or_else(|| {
            error(
                Some(header_line),
                format!("missing column {name} (header must be t_s,u_d_v,u_q_v, got {header:?})"),
            )
        })
    };
    let (col_t, col_d, col_q) = (column("t_s")?, column("u_d_v")?, column("u_q_v")?);
    if let Some(extra) = names
        .iter()
        .find(|n| !["t_s", "u_d_v", "u_q_v"].contains(n))
    {
        return Err(error(
            Some(header_line),
            format!("unknown column {extra:?} (header must be t_s,u_d_v,u_q_v)"),
        ));
    }
    if names.len() != 3 {
        return Err(error(
            Some(header_line),
            "duplicate column in the header".into(),
        ));
    }
    let mut commands: Vec<Command> = Vec::new();
    for (line, content) in lines {
        if content.trim().is_empty() {
            continue;
        }
        let fields: Vec<&str> = content.split(',').map(str::trim).collect();
        if fields.len() != 3 {
            return Err(error(
                Some(line),
                format!("expected 3 fields (t_s,u_d_v,u_q_v), got {}", fields.len()),
            ));
        }
        let value = |col: usize, name: &str| -> Result<f64, InputError> {
            let field = fields[col];
            let v: f64 = field
                .parse()
                .map_err(|_| error(Some(line), format!("{name}: {field:?} is not a number")))?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(error(Some(line), format!("{name}: {field} is not finite")))
            }
        };
        let t_s = value(col_t, "t_s")?;
        let u_dq_v = Vector2::new(value(col_d, "u_d_v")?, value(col_q, "u_q_v")?);
        if t_s < 0.0 {
            return Err(error(Some(line), format!("t_s = {t_s}: must be >= 0")));
        }
        if let Some(previous) = commands.last()
            && t_s <= previous.t_s
        {
            return Err(error(
                Some(line),
                format!(
                    "t_s = {t_s}: times must increase strictly (previous row t_s = {})",
                    previous.t_s
                ),
            ));
        }
        commands.push(Command { t_s, u_dq_v });
    }
    if commands.is_empty() {
        return Err(error(None, "no command rows after the header".into()));
    }
    Ok(commands)
}

/// The command in force at `t_s` (zero before the first row).
fn command_at(commands: &[Command], t_s: f64) -> Vector2<f64> {
    let index = commands.partition_point(|c| c.t_s <= t_s);
    index
        .checked_sub(1)
        .map_or_else(Vector2::zeros, |i| commands[i].u_dq_v)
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
    let machine = MachineData::load(&config.machine.data_file)
        .with_context(|| format!("{}: machine.data_file", args.config.display()))?;
    let text = std::fs::read_to_string(&args.input).map_err(|reason| InputError {
        path: args.input.clone(),
        line: None,
        message: format!("cannot read file: {reason}"),
    })?;
    let commands = parse_commands(&args.input, &text)?;
    if !args.speed.is_finite() {
        return Err(ArgumentError {
            option: "speed",
            message: format!("{} is not a finite number", args.speed),
        }
        .into());
    }
    let period_s = config.run.period_s();
    let dt_out = args.dt_out.unwrap_or(period_s);
    if !(dt_out.is_finite() && dt_out > 0.0) {
        return Err(ArgumentError {
            option: "dt-out",
            message: format!("{dt_out} must be a positive number of seconds"),
        }
        .into());
    }
    match args.vsi {
        VsiArg::Ideal => {}
        VsiArg::Average => config.plant.vsi = VsiModel::Average,
        VsiArg::Switching => config.plant.vsi = VsiModel::Switching,
    }
    let shaft_mode = if args.free_shaft {
        ShaftMode::LoadMachine
    } else {
        ShaftMode::SpeedSource
    };
    let mut plant = Plant::with_shaft_mode(&config, &machine, args.speed, shaft_mode)
        .with_context(|| format!("{}: plant parameters", args.config.display()))?;
    let t_end = commands.last().map_or(0.0, |c| c.t_s);
    let output_count = (t_end / dt_out * (1.0 + 1e-12)).floor() as u64 + 1;
    let mut out = String::new();
    write_row(&mut out, 0.0, &plant.truth());
    match args.vsi {
        VsiArg::Ideal => {
            let mut next_command = commands.partition_point(|c| c.t_s <= 0.0);
            for n in 1..output_count {
                let t_out = n as f64 * dt_out;
                // Advance through every command change before the output instant.
                loop {
                    let in_force = next_command
                        .checked_sub(1)
                        .map_or_else(Vector2::zeros, |i| commands[i].u_dq_v);
                    let (target, is_change) = match commands.get(next_command) {
                        Some(c) if c.t_s < t_out => (c.t_s, true),
                        _ => (t_out, false),
                    };
                    plant.advance_dq_voltage(&in_force, target - plant.time_s(), args.speed);
                    if !is_change {
                        break;
                    }
                    next_command += 1;
                }
                // The output instant as requested (the plant's clock, a sum of the
                // advanced durations, reaches it to rounding).
                write_row(&mut out, t_out, &plant.truth());
            }
        }
        VsiArg::Average | VsiArg::Switching => {
            let ratio = dt_out / period_s;
            if (ratio - ratio.round()).abs() > 1e-9 * ratio || ratio.round() < 1.0 {
                return Err(ArgumentError {
                    option: "dt-out",
                    message: format!(
                        "{dt_out} s must be a whole multiple of the control period {period_s} s \
                         with --vsi average or switching"
                    ),
                }
                .into());
            }
            let periods_per_row = ratio.round() as u64;
            let n_p = f64::from(machine.rsm.pole_pairs);
            for n in 1..output_count {
                for _ in 0..periods_per_row {
                    let now = plant.truth();
                    let omega_el = n_p * now.omega_m_rad_s;
                    let angle = n_p * now.theta_m_rad + 0.5 * omega_el * period_s;
                    let u_dq = command_at(&commands, now.t_s);
                    let svm = svm_from_alpha_beta(&alpha_beta_from_dq(&u_dq, angle), now.u_dc_v);
                    let actuation = Actuation {
                        u_alpha_beta_v: [svm.u_alpha_beta_v.x, svm.u_alpha_beta_v.y],
                        duty_abc: [svm.duty_abc.x, svm.duty_abc.y, svm.duty_abc.z],
                        ..Actuation::default()
                    };
                    plant.step(&actuation, args.speed);
                }
                write_row(&mut out, n as f64 * dt_out, &plant.truth());
            }
        }
    }
    let stdout = std::io::stdout();
    let mut lock = stdout.lock();
    lock.write_all(b"t_s,i_d_a,i_q_a,psi_d_wb,psi_q_wb,torque_nm,omega_m_rad_s,u_dc_v\n")
        .and_then(|()| lock.write_all(out.as_bytes()))
        .and_then(|()| lock.flush())
        .context("cannot write to stdout")?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Vec<Command>, InputError> {
        parse_commands(Path::new("in.csv"), text)
    }

    #[test]
    fn parses_commands_in_any_column_order() -> Result<(), InputError> {
        let c = parse("u_q_v,t_s,u_d_v\n1,0,2\n3,0.5,4\n\n")?;
        assert_eq!(c.len(), 2);
        assert_eq!(c[1].t_s, 0.5);
        assert_eq!(c[1].u_dq_v, Vector2::new(4.0, 3.0));
        assert_eq!(command_at(&c, 0.25), Vector2::new(2.0, 1.0));
        assert_eq!(command_at(&c, 0.5), Vector2::new(4.0, 3.0));
        let later = parse("t_s,u_d_v,u_q_v\n0.1,1,1\n0.2,1,1\n")?;
        assert_eq!(command_at(&later, 0.05), Vector2::zeros());
        Ok(())
    }

    #[test]
    fn malformed_input_names_the_line() {
        let cases = [
            ("t_s,u_d_v\n0,1\n", "line 1: missing column u_q_v"),
            ("t_s,u_d_v,u_q_v,x\n", "line 1: unknown column \"x\""),
            (
                "t_s,u_d_v,u_q_v\n0,1,2\n0.1,1\n",
                "line 3: expected 3 fields",
            ),
            (
                "t_s,u_d_v,u_q_v\n0,1,2\n0.1,NaN,2\n",
                "line 3: u_d_v: NaN is not finite",
            ),
            (
                "t_s,u_d_v,u_q_v\n0,1,2\n0.1,1,abc\n",
                "line 3: u_q_v: \"abc\" is not a number",
            ),
            (
                "t_s,u_d_v,u_q_v\n0,1,2\n0.2,1,2\n0.1,1,2\n",
                "line 4: t_s = 0.1: times must increase",
            ),
            (
                "t_s,u_d_v,u_q_v\n0,1,2\n0,1,2\n",
                "line 3: t_s = 0: times must increase",
            ),
            (
                "t_s,u_d_v,u_q_v\n-1,1,2\n",
                "line 2: t_s = -1: must be >= 0",
            ),
            ("t_s,u_d_v,u_q_v\n", "no command rows"),
            ("", "empty file"),
        ];
        for (text, expected) in cases {
            match parse(text) {
                Ok(_) => panic!("{text:?} parsed"),
                Err(err) => {
                    let message = err.to_string();
                    assert!(message.starts_with("in.csv:"), "{message}");
                    assert!(message.contains(expected), "{message:?} lacks {expected:?}");
                }
            }
        }
    }
}
