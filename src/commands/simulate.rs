//! `rsm-hil simulate`: plant and controller in lockstep in one process
//! ([`rsm_hil::simulation`]), a summary of the run, and optionally every cycle as CSV.

use std::fs::File;
use std::io::{BufWriter, Write as _};
use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::{Args, ValueEnum};
use rsm_config::{Config, ControllerKind, Override, Scenario, VsiModel};
use rsm_hil::simulation::csv::write_csv;
use rsm_hil::simulation::{
    MetricsSettings, RunMetrics, SimulationRun, controller_name, simulate, vsi_name,
};
use rsm_machine::fem::MachineData;

/// The current controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ControllerArg {
    /// CS-NMPC (eq. 14, RTI) with the offset-free EKF (eqs. 17-18).
    Nmpc,
    /// The gain-scheduled PI baseline with anti-windup.
    Pi,
}

impl From<ControllerArg> for ControllerKind {
    fn from(arg: ControllerArg) -> Self {
        match arg {
            ControllerArg::Nmpc => Self::Nmpc,
            ControllerArg::Pi => Self::Pi,
        }
    }
}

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

/// The options `run` and `simulate` share: the configuration file, the scenario and the
/// controller.
#[derive(Debug, Args)]
pub struct RunSelection {
    /// Run configuration (plant, controller, machine data, run).
    #[arg(long, value_name = "FILE", default_value = "config/default.toml")]
    pub config: PathBuf,
    /// Scenario: a name in the configuration's `run.scenarios_directory`, or a TOML file
    /// (contains `/` or ends in `.toml`; relative to the working directory). Default: the
    /// configuration's `run.scenario`.
    #[arg(long, value_name = "NAME|FILE")]
    pub scenario: Option<String>,
    /// Controller (default: the configuration's `controller.kind`).
    #[arg(long, value_enum)]
    pub controller: Option<ControllerArg>,
    /// Override a key of the configuration (dotted, e.g. `plant.dc_link.capacitance_f=2e-3`,
    /// `plant.sensors.current_gain_error[1]=0.02`) or of the scenario
    /// (`scenario.speed_ref_rad_s=120`, `scenario.torque_steps_nm=[0,40,0]`); the value in
    /// TOML syntax (a bare word is a string). Repeatable, checked as the file is; relative
    /// paths resolve against the configuration's directory. `--scenario` and
    /// `--controller` apply after these.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

impl RunSelection {
    /// The configuration file with the `--set` overrides, then the `--scenario` and
    /// `--controller` overrides ([`apply_selection`]), for a run in this process: the
    /// scenario overrides stay in the configuration ([`Config::load_scenario`]).
    pub fn load_config_in_process(&self) -> anyhow::Result<Config> {
        let overrides = self
            .set
            .iter()
            .map(|setting| Override::parse(setting))
            .collect::<Result<Vec<_>, _>>()?;
        let mut config = Config::load_with_overrides(&self.config, &overrides)?;
        apply_selection(
            &mut config,
            self.scenario.as_deref(),
            self.controller.map(Into::into),
        )?;
        Ok(config)
    }

    /// As [`RunSelection::load_config_in_process`], for processes that read the
    /// configuration from a file: a scenario with `scenario.KEY` overrides is written to a
    /// file of its own name under the temporary directory (named by its contents, so the
    /// same scenario reuses it) that `run.scenario` then names.
    pub fn load_config(&self) -> anyhow::Result<Config> {
        let mut config = self.load_config_in_process()?;
        if !config.scenario_overrides().is_empty() {
            let scenario = config.load_scenario()?;
            let text = scenario
                .to_toml_string()
                .context("cannot serialise the overridden scenario")?;
            let dir = std::env::temp_dir()
                .join("rsm-hil-scenarios")
                .join(format!("{:016x}", fnv1a(text.as_bytes())));
            std::fs::create_dir_all(&dir)
                .with_context(|| format!("{}: cannot create directory", dir.display()))?;
            let path = dir.join(format!("{}.toml", scenario.name));
            std::fs::write(&path, text)
                .with_context(|| format!("{}: cannot write file", path.display()))?;
            config.run.scenario = path.display().to_string();
            config.clear_scenario_overrides();
        }
        Ok(config)
    }
}

/// FNV-1a of `bytes` (a file name from contents; not a security hash).
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

/// Puts a `--scenario` and a `--controller` into `config`: a scenario file relative to the
/// working directory becomes absolute, since the configuration resolves it (and the
/// processes of `run` read it) elsewhere.
pub fn apply_selection(
    config: &mut Config,
    scenario: Option<&str>,
    controller: Option<ControllerKind>,
) -> anyhow::Result<()> {
    if let Some(kind) = controller {
        config.controller.kind = kind;
    }
    if let Some(scenario) = scenario {
        let is_path = scenario.contains('/') || scenario.ends_with(".toml");
        config.run.scenario = if is_path && Path::new(scenario).is_relative() {
            std::path::absolute(scenario)
                .with_context(|| format!("--scenario {scenario}"))?
                .display()
                .to_string()
        } else {
            scenario.to_owned()
        };
    }
    Ok(())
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

/// The machine data and the scenario of `config` (loaded from `path`, named in messages).
pub fn load_setup(config: Config, path: &Path) -> anyhow::Result<(Config, MachineData, Scenario)> {
    let machine = MachineData::load(&config.machine.data_file)
        .with_context(|| format!("{}: machine.data_file", path.display()))?;
    let scenario = config.load_scenario()?;
    Ok((config, machine, scenario))
}

/// Runs `rsm-hil simulate`.
pub fn run(args: SimulateArgs) -> anyhow::Result<()> {
    let mut config = args.selection.load_config_in_process()?;
    if let Some(vsi) = args.vsi {
        config.plant.vsi = vsi.into();
    }
    let (config, machine, scenario) = load_setup(config, &args.selection.config)?;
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
