//! `rsm-hil report`: the paper's figures of a recording (PNG) and its summary.json.

use std::path::PathBuf;

use clap::Args;
use rsm_hil::report::{ReportError, Summary, default_out_dir, generate};

/// Arguments of `rsm-hil report`.
#[derive(Debug, Args)]
pub struct ReportArgs {
    /// The recording (MCAP).
    pub file: PathBuf,
    /// A second recording, drawn to the right of the first (the paper: NMPC left, PI right).
    #[arg(long, value_name = "FILE2")]
    pub compare: Option<PathBuf>,
    /// Output directory; default `<file stem>-report` next to the recording.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Print summary.json's contents and the figures' paths as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs `rsm-hil report`.
pub fn run(args: ReportArgs) -> anyhow::Result<()> {
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| default_out_dir(&args.file));
    // A recording that cannot be read is bad input (exit code 2): hand its error on as is.
    let report = generate(&args.file, args.compare.as_deref(), &out).map_err(|e| match e {
        ReportError::Read(read) => anyhow::Error::from(read),
        other => anyhow::Error::from(other),
    })?;
    let runs = std::iter::once(&report.summary.run).chain(report.summary.compare.as_ref());
    for warning in runs.clone().flat_map(|s| &s.warnings) {
        eprintln!("warning: {warning}");
    }
    if args.json {
        let json = serde_json::json!({
            "summary": report.summary,
            "summary_file": report.summary_path,
            "figures": report.figures,
        });
        println!("{}", serde_json::to_string_pretty(&json)?);
        return Ok(());
    }
    for summary in runs {
        print_summary(summary);
    }
    println!("figures:");
    for figure in &report.figures {
        println!("  {}", figure.display());
    }
    println!("summary:  {}", report.summary_path.display());
    Ok(())
}

fn print_summary(s: &Summary) {
    println!("recording:            {}", s.recording);
    println!(
        "controller:           {}",
        s.controller.unwrap_or("unknown")
    );
    println!("cycles:               {}", s.cycles);
    println!(
        "deadline misses:      {}",
        s.deadline_misses
            .map_or("n/a (no CycleTiming)".to_owned(), |n| n.to_string())
    );
    match s.turnaround_us {
        Some(t) => println!(
            "turnaround [us]:      p50 {:.1}  p99 {:.1}  p99.9 {:.1}  max {:.1}",
            t.p50, t.p99, t.p999, t.max
        ),
        None => println!("turnaround [us]:      n/a (no CycleTiming)"),
    }
    println!(
        "rms current error:    {}",
        s.rms_current_error_a
            .map_or("n/a".to_owned(), |v| format!("{v:.3} A"))
    );
    println!();
}
