//! `rsm-hil simulate`: plant and controller in lockstep in one process
//! ([`rsm_hil::simulation`]), a summary of the run, and optionally every cycle as CSV.

use std::fs::File;
use std::io::{BufWriter, Write as _};
use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, ValueEnum};
use rsm_config::VsiModel;
use rsm_hil::loader::machine_and_scenario;
use rsm_hil::simulation::csv::write_csv;
use rsm_hil::simulation::{
    MetricsSettings, RunMetrics, SimulationRun, controller_name, simulate, vsi_name,
};

use super::selection::RunSelection;

/// The RSM inverter model of the plant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum VsiArg {
    /// Period-average voltage of the SVM duty cycles.
    Average,
    /// 7-segment switching pattern with its switching instants.
    Switching,
}

impl From<VsiArg> for VsiModel {
    fn from(arg: VsiArg) -> Self {
        match arg {
            VsiArg::Average => Self::Average,
            VsiArg::Switching => Self::Switching,
        }
    }
}

/// Arguments of `rsm-hil simulate`.
#[derive(Debug, Args)]
pub struct SimulateArgs {
    /// Configuration, scenario, controller.
    #[command(flatten)]
    pub selection: RunSelection,
    /// Inverter model of the plant (default: the configuration's `plant.vsi`).
    #[arg(long, value_enum)]
    pub vsi: Option<VsiArg>,
    /// Print only the summary as JSON: {"controller", "scenario", "cycles",
    /// "rms_current_error_a", "max_current_error_a", "hexagon_violations",
    /// "disk_violations", "qp_failures", "compute_us": {"p50", "p99", "max"},
    /// "steps": [{"t_s", "torque_ref_nm", "i_ref_a": [d, q], "settling_time_s",
    /// "steady_error_a", "reached", "voltage_saturated_fraction"}]}.
    #[arg(long)]
    pub json: bool,
    /// Write every cycle to this CSV file (header with units).
    #[arg(long, value_name = "FILE")]
    pub csv: Option<PathBuf>,
}

/// Runs `rsm-hil simulate`.
pub fn run(args: SimulateArgs) -> anyhow::Result<()> {
    let mut config = args.selection.load_config_in_process()?;
    if let Some(vsi) = args.vsi {
        config.plant.vsi = vsi.into();
    }
    let (machine, scenario) = machine_and_scenario(&config)?;
    let run = simulate(&config, &machine, scenario)?;
    let settings = MetricsSettings::default();
    let metrics = run.metrics(&settings);
    if let Some(path) = &args.csv {
        let file = File::create(path)
            .with_context(|| format!("{}: cannot create file", path.display()))?;
        let mut out = BufWriter::new(file);
        write_csv(&run.records, &mut out)
            .and_then(|()| out.flush())
            .with_context(|| format!("{}: cannot write file", path.display()))?;
    }
    if args.json {
        println!(
            "{}",
            serde_json::to_string(&metrics).context("cannot serialise the summary")?
        );
    } else {
        print!("{}", summary_table(&run, &metrics, &settings));
    }
    Ok(())
}

/// The human-readable summary.
fn summary_table(run: &SimulationRun, m: &RunMetrics, settings: &MetricsSettings) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    // Writing to a String cannot fail.
    let _ = writeln!(
        s,
        "simulate: controller {}, scenario {} ({} rad/s), vsi {}, {} cycles of {} us",
        controller_name(run.controller),
        m.scenario,
        run.scenario.speed_ref_rad_s,
        vsi_name(run.vsi),
        m.cycles,
        run.period_s * 1e6
    );
    let _ = writeln!(
        s,
        "current error |i_ref - i|: rms {:.4} A, max {:.3} A",
        m.rms_current_error_a, m.max_current_error_a
    );
    let _ = writeln!(
        s,
        "voltage: {} outside the dq safety hexagon, {} outside the disk u_dc/sqrt(3), \
         {} limited to the inverter hexagon by the SVM",
        m.hexagon_violations, m.disk_violations, m.inverter_hexagon_limited
    );
    let _ = writeln!(s, "solver failures (safe fallback sent): {}", m.qp_failures);
    let _ = writeln!(
        s,
        "compute (feedback + prepare): p50 {:.2} us, p99 {:.2} us, max {:.2} us",
        m.compute_us.p50, m.compute_us.p99, m.compute_us.max
    );
    let _ = writeln!(
        s,
        "steps (band {} % of max(|i_ref|, {} A), steady window the last {} %, saturated: \
         |u_cmd| >= {} u_dc/sqrt(3)):",
        settings.band_fraction * 100.0,
        settings.reference_floor_a,
        settings.steady_window_fraction * 100.0,
        settings.saturation_fraction
    );
    let _ = writeln!(
        s,
        "{:>8} {:>10} {:>9} {:>9} {:>11} {:>14} {:>8} {:>10}",
        "t_s",
        "torque_nm",
        "i_d_a",
        "i_q_a",
        "settling_ms",
        "steady_error_a",
        "reached",
        "saturated"
    );
    for step in &m.steps {
        let settling = step
            .settling_time_s
            .map_or_else(|| "-".to_owned(), |t| format!("{:.2}", t * 1e3));
        let _ = writeln!(
            s,
            "{:>8.3} {:>10.2} {:>9.3} {:>9.3} {:>11} {:>14.5} {:>8} {:>9.1}%",
            step.t_s,
            step.torque_ref_nm,
            step.i_ref_a[0],
            step.i_ref_a[1],
            settling,
            step.steady_error_a,
            if step.reached { "yes" } else { "no" },
            step.voltage_saturated_fraction * 100.0
        );
    }
    s
}
