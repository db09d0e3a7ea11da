//! `rsm-hil sweep`: campaigns of simulations ([`rsm_hil::sweep`]): `plan` a sweep file into
//! a trial list, `run` trials, `report` a results file.

use std::io::Write as _;
use std::path::PathBuf;

use anyhow::Context as _;
use clap::{Args, Subcommand};
use rsm_hil::sweep::plan::{plan, write_trials};
use rsm_hil::sweep::report::report;
use rsm_hil::sweep::run::{Output, read_trials, run_all, run_one};

/// `rsm-hil sweep` subcommands.
#[derive(Debug, Subcommand)]
pub enum SweepCommand {
    /// Write the trial list of a sweep file (JSON lines: id, index, seed, overrides,
    /// config), deterministically.
    ///
    /// The sweep file names a base configuration (relative to the sweep file), scenarios,
    /// controllers, `[set]` overrides of every trial, `[grid]` axes (`"key" = [values]`)
    /// and `[monte_carlo]` axes (`"key" = { normal = [mean, sd] }` or `{ uniform = [lo,
    /// hi] }`, `samples` per grid point, `seed`). Keys are those of `simulate --set`.
    /// Bad sweep files exit 2 naming the key and the line.
    Plan(PlanArgs),
    /// Run trials: one (`--index`, e.g. $SLURM_ARRAY_TASK_ID or $JOB_COMPLETION_INDEX) or
    /// all on N local worker threads, with a progress bar on a terminal.
    ///
    /// Each trial is one JSON line {"id", "index", "seed", "overrides", "ok", "error",
    /// "metrics" (the `simulate --json` summary), "wall_s", "config"}. A failing trial is a
    /// result with its error; the exit code is 0 when every trial has a result (the count
    /// of failures is printed), 2 for a bad trial file. With an existing results file the
    /// trials already in it are skipped (resume); a run of all trials leaves it sorted by
    /// index.
    Run(RunArgs),
    /// Figures (PNG) and summary.json of a results file: the RMS current error per
    /// controller, against each swept parameter, the worst trials with the command that
    /// reproduces each.
    Report(ReportArgs),
}

/// Arguments of `sweep plan`.
#[derive(Debug, Args)]
pub struct PlanArgs {
    /// The sweep file (TOML).
    #[arg(value_name = "SWEEP.toml")]
    pub sweep: PathBuf,
    /// The trial list to write (`-`: standard output, the default).
    #[arg(long, value_name = "TRIALS", default_value = "-")]
    pub out: PathBuf,
}

/// Arguments of `sweep run`.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// The trial list (JSON lines of `sweep plan`).
    #[arg(value_name = "TRIALS")]
    pub trials: PathBuf,
    /// Run only the trial of this index.
    #[arg(long, value_name = "I", conflicts_with = "jobs")]
    pub index: Option<u64>,
    /// Worker threads for all trials (default: the CPUs available).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..=4096))]
    pub jobs: Option<u64>,
    /// The results file (appended to; resumed); `-` for standard output (the default).
    #[arg(long, value_name = "RESULTS", default_value = "-")]
    pub out: PathBuf,
    /// Base configuration of every trial instead of each trial's `config`.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
}

/// Arguments of `sweep report`.
#[derive(Debug, Args)]
pub struct ReportArgs {
    /// The results file (JSON lines of `sweep run`).
    #[arg(value_name = "RESULTS")]
    pub results: PathBuf,
    /// The directory of the figures and summary.json.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
}

/// Runs `rsm-hil sweep`.
pub fn run(command: SweepCommand) -> anyhow::Result<()> {
    match command {
        SweepCommand::Plan(args) => {
            let trials = plan(&args.sweep)?;
            let mut text = Vec::new();
            write_trials(&trials, &mut text).context("cannot serialise the trials")?;
            if args.out.as_os_str() == "-" {
                let mut out = std::io::stdout().lock();
                out.write_all(&text)
                    .and_then(|()| out.flush())
                    .context("cannot write to stdout")?;
            } else {
                std::fs::write(&args.out, &text)
                    .with_context(|| format!("{}: cannot write file", args.out.display()))?;
                eprintln!(
                    "sweep plan: {} trials written to {}",
                    trials.len(),
                    args.out.display()
                );
            }
            Ok(())
        }
        SweepCommand::Run(args) => {
            let trials = read_trials(&args.trials)?;
            let output = if args.out.as_os_str() == "-" {
                Output::Stdout
            } else {
                Output::File(args.out.clone())
            };
            let config = args.config.as_deref();
            let counts = match args.index {
                Some(index) => run_one(&trials, &args.trials, index, config, &output)?,
                None => {
                    let jobs = args.jobs.map_or_else(
                        || std::thread::available_parallelism().map_or(1, usize::from),
                        |n| usize::try_from(n).unwrap_or(1),
                    );
                    run_all(&trials, &args.trials, jobs, config, &output)?
                }
            };
            eprintln!(
                "sweep run: {} trials: {} run ({} ok, {} failed), {} already in the results, \
                 {:.2} s",
                counts.trials,
                counts.ok + counts.failed,
                counts.ok,
                counts.failed,
                counts.skipped,
                counts.wall_s
            );
            Ok(())
        }
        SweepCommand::Report(args) => {
            let summary = report(&args.results, &args.out)?;
            println!(
                "sweep report: {} trials ({} ok, {} failed), figures and summary.json in {}",
                summary.trials,
                summary.ok,
                summary.failed,
                args.out.display()
            );
            for group in &summary.groups {
                match &group.rms_current_error_a {
                    Some(s) => println!(
                        "  {}: {} trials, rms error p50 {:.4} A, p90 {:.4} A, max {:.4} A, {} with \
                         violations or QP failures",
                        group.group, group.ok, s.p50, s.p90, s.max, group.trials_with_violations
                    ),
                    None => println!("  {}: no completed trial", group.group),
                }
            }
            if !summary.worst.is_empty() {
                println!("worst trials:");
                for t in &summary.worst {
                    println!(
                        "  {} ({}) rms {:.4} A: {}",
                        t.id,
                        t.group,
                        t.rms_current_error_a.unwrap_or(f64::NAN),
                        t.command
                    );
                }
            }
            if !summary.failures.is_empty() {
                println!("failed trials:");
                for t in &summary.failures {
                    println!(
                        "  {}: {}\n    {}",
                        t.id,
                        t.error.as_deref().unwrap_or(""),
                        t.command
                    );
                }
            }
            Ok(())
        }
    }
}
