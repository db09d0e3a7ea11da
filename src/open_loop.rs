//! The plant emulator driven open loop by dq voltage commands, for model validation
//! (`rsm-hil plant open-loop`, issue 3 item 8).
//!
//! Commands ([`parse_commands`]): a CSV text with the header `t_s,u_d_v,u_q_v` (columns in
//! any order, no others), one command per row, strictly increasing times from `t_s >= 0`;
//! each command is held from its time until the next row; before the first row the voltage
//! is zero; the last row's time is the end of the run.
//!
//! * [`Drive::Ideal`]: the dq voltage is applied directly and continuously to the RSM,
//!   switching exactly at the row times: no modulation, hold or delay.
//! * [`Drive::Inverter`]: at every control instant `t_k` the command in force goes through
//!   the controllers' output stage ([`rsm_controller::actuation::output_stage`]: alpha-beta,
//!   then SVM at the true DC-link voltage, limited to the hexagon) with the true rotor
//!   angle advanced by half a period, `n_p θ_m(t_k) + ω_el(t_k) T_s/2` (the mean angle of the
//!   period it is applied over: the open-loop driver has no computation delay, so it is
//!   applied at once, over period k), and is applied by the configured inverter model.

use std::path::{Path, PathBuf};

use nalgebra::Vector2;
use rsm_config::Config;
use rsm_controller::actuation::{StageTiming, output_stage};
use rsm_ipc::{Actuation, PlantTruth};
use rsm_machine::fem::MachineData;
use rsm_plant::{Plant, PlantError, ShaftMode};

/// A malformed command file: names the file, the line and the reason.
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

/// One voltage command: `u_dq_v` from `t_s` on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VoltageCommand {
    /// Its start in s.
    pub t_s: f64,
    /// The dq voltage in V.
    pub u_dq_v: Vector2<f64>,
}

/// Reads and parses the command file `path` ([`parse_commands`]).
pub fn read_commands(path: &Path) -> Result<Vec<VoltageCommand>, InputError> {
    let text = std::fs::read_to_string(path).map_err(|reason| InputError {
        path: path.to_path_buf(),
        line: None,
        message: format!("cannot read file: {reason}"),
    })?;
    parse_commands(path, &text)
}

/// Parses the commands of `text`, the contents of the file `path` (see the module
/// documentation).
pub fn parse_commands(path: &Path, text: &str) -> Result<Vec<VoltageCommand>, InputError> {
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
    let mut commands: Vec<VoltageCommand> = Vec::new();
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
        commands.push(VoltageCommand { t_s, u_dq_v });
    }
    if commands.is_empty() {
        return Err(error(None, "no command rows after the header".into()));
    }
    Ok(commands)
}

/// The command in force at `t_s` (zero before the first row).
pub fn command_at(commands: &[VoltageCommand], t_s: f64) -> Vector2<f64> {
    let index = commands.partition_point(|c| c.t_s <= t_s);
    index
        .checked_sub(1)
        .map_or_else(Vector2::zeros, |i| commands[i].u_dq_v)
}

/// The actuation of the dq command `u_dq_v` at the sampling instant of `now`: the
/// controllers' output stage with the half-period angle advance of an undelayed command.
pub fn actuation_at(
    u_dq_v: &Vector2<f64>,
    now: &PlantTruth,
    pole_pairs: f64,
    period_s: f64,
) -> Actuation {
    output_stage(
        u_dq_v,
        pole_pairs * now.theta_m_rad,
        pole_pairs * now.omega_m_rad_s,
        0.5 * period_s,
        now.u_dc_v,
    )
    .actuation(0, &StageTiming::default(), 0, 0)
}

/// How the commands reach the machine.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Drive {
    /// The dq voltage directly, continuously (no inverter).
    Ideal,
    /// Through the SVM and the configuration's inverter model (`plant.vsi`), once per
    /// control period.
    Inverter,
}

/// One open-loop run.
#[derive(Debug, Clone, Copy)]
pub struct OpenLoop<'a> {
    /// The commands (from [`parse_commands`]; at least one).
    pub commands: &'a [VoltageCommand],
    /// How they reach the machine.
    pub drive: Drive,
    /// The shaft: an ideal speed source at `speed_rad_s`, or the load machine with its
    /// speed loop (reference `speed_rad_s`).
    pub shaft: ShaftMode,
    /// Mechanical speed in rad/s.
    pub speed_rad_s: f64,
    /// Output interval in s (with [`Drive::Inverter`] a whole multiple of the period).
    pub dt_out_s: f64,
}

/// Failure of an open-loop run.
#[derive(Debug, thiserror::Error)]
pub enum OpenLoopError {
    /// The output interval is not a whole multiple of the control period (an inverter
    /// drive).
    #[error(
        "the output interval {dt_out_s} s must be a whole multiple of the control period {period_s} s"
    )]
    OutputInterval {
        /// The output interval in s.
        dt_out_s: f64,
        /// The control period in s.
        period_s: f64,
    },
    /// The plant could not be built from the configuration.
    #[error("{}: plant parameters", config.display())]
    Plant {
        /// The configuration file.
        config: PathBuf,
        /// Why.
        #[source]
        source: PlantError,
    },
}

/// The plant's truth at t = 0 and at every output instant `n * dt_out_s` up to the last
/// command's time, as `(t_s, truth)` with `t_s` the instant as requested (the plant's
/// clock, a sum of the advanced durations, reaches it to rounding).
pub fn run_open_loop(
    config: &Config,
    machine: &MachineData,
    run: &OpenLoop<'_>,
) -> Result<Vec<(f64, PlantTruth)>, OpenLoopError> {
    let commands = run.commands;
    let period_s = config.run.period_s();
    let dt_out = run.dt_out_s;
    let periods_per_row = match run.drive {
        Drive::Ideal => 0,
        Drive::Inverter => {
            let ratio = dt_out / period_s;
            if (ratio - ratio.round()).abs() > 1e-9 * ratio || ratio.round() < 1.0 {
                return Err(OpenLoopError::OutputInterval {
                    dt_out_s: dt_out,
                    period_s,
                });
            }
            ratio.round() as u64
        }
    };
    let mut plant =
        Plant::with_shaft_mode(config, machine, run.speed_rad_s, run.shaft).map_err(|source| {
            OpenLoopError::Plant {
                config: config.file().to_path_buf(),
                source,
            }
        })?;
    let t_end = commands.last().map_or(0.0, |c| c.t_s);
    let output_count = (t_end / dt_out * (1.0 + 1e-12)).floor() as u64 + 1;
    let mut rows = Vec::with_capacity(usize::try_from(output_count).unwrap_or(0));
    rows.push((0.0, plant.truth()));
    let n_p = f64::from(machine.rsm.pole_pairs);
    let mut next_command = commands.partition_point(|c| c.t_s <= 0.0);
    for n in 1..output_count {
        let t_out = n as f64 * dt_out;
        match run.drive {
            Drive::Ideal => loop {
                // Advance through every command change before the output instant.
                let in_force = next_command
                    .checked_sub(1)
                    .map_or_else(Vector2::zeros, |i| commands[i].u_dq_v);
                let (target, is_change) = match commands.get(next_command) {
                    Some(c) if c.t_s < t_out => (c.t_s, true),
                    _ => (t_out, false),
                };
                plant.advance_dq_voltage(&in_force, target - plant.time_s(), run.speed_rad_s);
                if !is_change {
                    break;
                }
                next_command += 1;
            },
            Drive::Inverter => {
                for _ in 0..periods_per_row {
                    let now = plant.truth();
                    let u_dq = command_at(commands, now.t_s);
                    plant.step(&actuation_at(&u_dq, &now, n_p, period_s), run.speed_rad_s);
                }
            }
        }
        rows.push((t_out, plant.truth()));
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Vec<VoltageCommand>, InputError> {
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

    /// The actuation of a command is the one a controller's output stage sends for it,
    /// with half a period of angle advance: the alpha-beta reference is (to the bit) the dq
    /// command turned by `n_p θ + 0.5 ω_el T_s` (the driver's formula before it used the
    /// output stage), and the duty cycles realise it (inside the hexagon).
    #[test]
    fn the_actuation_is_the_output_stage_with_half_a_period_of_advance() {
        let now = PlantTruth {
            theta_m_rad: 0.3,
            omega_m_rad_s: 157.0,
            u_dc_v: 556.0,
            ..PlantTruth::default()
        };
        let u_dq = Vector2::new(20.0, 150.0);
        let actuation = actuation_at(&u_dq, &now, 4.0, 250e-6);
        let omega_el = 4.0 * 157.0;
        let angle = 4.0 * 0.3 + 0.5 * omega_el * 250e-6;
        let expected = rsm_inverter::alpha_beta_from_dq(&u_dq, angle);
        assert_eq!(actuation.u_alpha_beta_v, [expected.x, expected.y]);
        let applied = rsm_inverter::alpha_beta_mean_from_duty(
            &nalgebra::Vector3::from(actuation.duty_abc),
            556.0,
        );
        assert!(
            (applied - expected).norm() < 1e-9 * expected.norm(),
            "{applied}"
        );
    }
}
