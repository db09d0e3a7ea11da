//! `rsm-hil bench controller`: the controller's stage durations over a closed-loop run
//! ([`rsm_hil::simulation`], the paper's scenario by default).
//!
//! Stages, per cycle (all wall-clock, `std::time::Instant`, in us):
//!
//! - `ekf`: the estimator, as the controller times it (`Actuation::ekf_ns`);
//! - `rti_feedback`: references, the QP and the output stage after the EKF, as the
//!   controller times it (`Actuation::feedback_ns`);
//! - `rti_preparation`: the `prepare` call, timed around it;
//! - `feedback_call`: the `feedback` call (EKF + RTI feedback), timed around it: the
//!   sample-to-actuation latency;
//! - `whole_cycle`: `feedback` + `prepare` calls.
//!
//! Every figure contains one clock reading pair; its cost (an empty timed region) is
//! measured and printed as `clock`.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use clap::{Args, Subcommand};
use rsm_config::{Config, NmpcConfig};
use rsm_controller::actuation::elapsed_ns;
use rsm_hil::loader::machine_and_scenario;
use rsm_hil::simulation::{CycleRecord, Simulation, controller_name};
use rsm_ipc::{LatencyHistogram, LatencySummary};
use serde::Serialize;

use super::error::ArgumentError;
use super::selection::apply_selection;

/// Subcommands of `rsm-hil bench`.
#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Time the controller's stages (EKF, RTI preparation, RTI feedback, whole cycle) over
    /// a closed-loop simulation, printing p50/p99/p99.9/max in us.
    ///
    /// Runs the scenario with the configured controller and plant in lockstep (as
    /// `rsm-hil simulate`); EKF and RTI feedback are the controller's own stage timings,
    /// preparation and whole cycle are timed around the calls. The cost of one clock
    /// reading pair is printed too: every figure includes it once.
    Controller(BenchControllerArgs),
}

/// Arguments of `rsm-hil bench controller`.
#[derive(Debug, Args)]
pub struct BenchControllerArgs {
    /// Run configuration.
    #[arg(long, value_name = "FILE", default_value = "config/default.toml")]
    pub config: PathBuf,
    /// Scenario name or file (default `paper-157`).
    #[arg(long, value_name = "NAME|FILE", default_value = "paper-157")]
    pub scenario: String,
    /// Shooting intervals N of the NMPC (in the range of `controller.nmpc.shooting_intervals`,
    /// 1..=20; default: the configuration's), with the configured horizon.
    #[arg(long, value_name = "N")]
    pub shooting_intervals: Option<usize>,
    /// Print only JSON: {"controller", "scenario", "shooting_intervals", "cycles",
    /// "clock_ns", "stages_us": {"ekf", "rti_preparation", "rti_feedback",
    /// "feedback_call", "whole_cycle"} each {"p50", "p99", "p99_9", "max"},
    /// "qp_iterations": {"p50", "p99", "max"}, "loop_s" (wall time of the whole closed
    /// loop: `rsm-hil simulate`'s loop for this configuration, the baseline of
    /// `scripts/bench-lockstep.sh`)}.
    #[arg(long)]
    pub json: bool,
}

/// Percentiles in us.
#[derive(Debug, Serialize)]
struct Percentiles {
    p50: f64,
    p99: f64,
    p99_9: f64,
    max: f64,
}

impl From<LatencySummary> for Percentiles {
    fn from(s: LatencySummary) -> Self {
        let us = |ns: u64| ns as f64 / 1e3;
        Self {
            p50: us(s.p50_ns),
            p99: us(s.p99_ns),
            p99_9: us(s.p999_ns),
            max: us(s.max_ns),
        }
    }
}

/// The stages, in the order printed.
#[derive(Debug, Serialize)]
struct Stages {
    ekf: Percentiles,
    rti_preparation: Percentiles,
    rti_feedback: Percentiles,
    feedback_call: Percentiles,
    whole_cycle: Percentiles,
}

/// QP iterations per feedback.
#[derive(Debug, Serialize)]
struct Iterations {
    p50: u64,
    p99: u64,
    max: u64,
}

/// The `--json` output.
#[derive(Debug, Serialize)]
struct Report {
    controller: &'static str,
    scenario: String,
    shooting_intervals: usize,
    cycles: u64,
    clock_ns: f64,
    stages_us: Stages,
    qp_iterations: Iterations,
    loop_s: f64,
}

/// Runs `rsm-hil bench ...`.
pub fn run(command: BenchCommand) -> anyhow::Result<()> {
    match command {
        BenchCommand::Controller(args) => controller(&args),
    }
}

/// The summary of `value` over every record.
fn summary(records: &[CycleRecord], value: impl Fn(&CycleRecord) -> u64) -> LatencySummary {
    let mut histogram = LatencyHistogram::new();
    for r in records {
        histogram.record(value(r));
    }
    histogram.summary()
}

/// Median cost in ns of an empty region timed like the stages.
fn clock_cost_ns() -> u64 {
    let mut histogram = LatencyHistogram::new();
    for _ in 0..100_000 {
        let start = Instant::now();
        histogram.record(elapsed_ns(start));
    }
    histogram.summary().p50_ns
}

fn controller(args: &BenchControllerArgs) -> anyhow::Result<()> {
    let mut config = Config::load(&args.config)?;
    apply_selection(&mut config, Some(&args.scenario), None)?;
    let (machine, scenario) = machine_and_scenario(&config)?;
    if let Some(n) = args.shooting_intervals {
        config.controller.nmpc.shooting_intervals = NmpcConfig::SHOOTING_INTERVALS
            .check_usize(n)
            .map_err(|reason| ArgumentError {
            option: "shooting-intervals",
            message: format!("{n}: {reason}"),
        })?;
    }
    let simulation =
        Simulation::new(&config, &machine, scenario).context("cannot set up the closed loop")?;
    let loop_start = Instant::now();
    let run = simulation.run().context("the closed loop failed")?;
    let loop_s = loop_start.elapsed().as_secs_f64();
    let records = &run.records;
    let stages = Stages {
        ekf: summary(records, |r| r.actuation.ekf_ns).into(),
        rti_preparation: summary(records, |r| r.prepare_call_ns).into(),
        rti_feedback: summary(records, |r| r.actuation.feedback_ns).into(),
        feedback_call: summary(records, |r| r.feedback_call_ns).into(),
        whole_cycle: summary(records, CycleRecord::compute_ns).into(),
    };
    let iterations = summary(records, |r| r.state.qp_iterations);
    let report = Report {
        controller: controller_name(run.controller),
        scenario: run.scenario.name.clone(),
        shooting_intervals: config.controller.nmpc.shooting_intervals,
        cycles: records.len() as u64,
        clock_ns: clock_cost_ns() as f64,
        stages_us: stages,
        qp_iterations: Iterations {
            p50: iterations.p50_ns,
            p99: iterations.p99_ns,
            max: iterations.max_ns,
        },
        loop_s,
    };
    if args.json {
        println!(
            "{}",
            serde_json::to_string(&report).context("cannot serialise the report")?
        );
        return Ok(());
    }
    println!(
        "bench controller: {} (N = {}), closed loop of {} ({} cycles), all in us; \
         each figure includes one clock reading pair ({} ns)",
        report.controller,
        report.shooting_intervals,
        report.scenario,
        report.cycles,
        report.clock_ns
    );
    println!(
        "{:<16} {:>9} {:>9} {:>9} {:>9}",
        "stage", "p50", "p99", "p99.9", "max"
    );
    let s = &report.stages_us;
    for (name, p) in [
        ("ekf", &s.ekf),
        ("rti_preparation", &s.rti_preparation),
        ("rti_feedback", &s.rti_feedback),
        ("feedback_call", &s.feedback_call),
        ("whole_cycle", &s.whole_cycle),
    ] {
        println!(
            "{name:<16} {:>9.3} {:>9.3} {:>9.3} {:>9.3}",
            p.p50, p.p99, p.p99_9, p.max
        );
    }
    println!(
        "qp iterations per feedback: p50 {}, p99 {}, max {}",
        report.qp_iterations.p50, report.qp_iterations.p99, report.qp_iterations.max
    );
    println!("whole closed loop: {:.4} s", report.loop_s);
    Ok(())
}
