//! `recorder`: the recorder process of the HIL set ([`rsm_hil::hil::recorder`]). Prints
//! `ready` when it subscribes to every stream and, at the end, its summary as one JSON
//! line. Exit codes: 0 done, 1 error, 2 bad input, 4 the run went through but its recording
//! failed (the summary is printed, the error on stderr).

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use rsm_hil::hil::READY_LINE;
use rsm_hil::hil::recorder::{
    PROGRESS_PREFIX, RECORDING_FAILED_EXIT_CODE, RecorderError, run_recorder_with_progress,
};
use rsm_hil::hil::setup::{ProcessArgs, ProcessSetup};

/// The recorder of the HIL process set: every sample of every stream into one MCAP file
/// with the configuration inside, and the summary of the deadline monitor's records.
#[derive(Debug, Parser)]
#[command(name = "recorder", version, long_about = None)]
struct Cli {
    #[command(flatten)]
    common: ProcessArgs,
    /// The MCAP file to write (replaced if it exists).
    #[arg(long, value_name = "FILE", required_unless_present = "no_output")]
    output: Option<PathBuf>,
    /// Write no file; only summarise.
    #[arg(long, conflicts_with = "output")]
    no_output: bool,
    /// Print the run so far (`progress {json}`) on stdout at this interval, for the
    /// launcher's terminal status line.
    #[arg(long, value_name = "MS")]
    progress_interval_ms: Option<u64>,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let setup = match ProcessSetup::load(&cli.common) {
        Ok(setup) => setup,
        Err(e) => {
            eprintln!("recorder: error: {:#}", anyhow::Error::from(e));
            return ExitCode::from(2);
        }
    };
    let interval = cli
        .progress_interval_ms
        .map(std::time::Duration::from_millis);
    let on_progress = |p: &rsm_hil::hil::recorder::RunProgress| {
        if let Ok(json) = serde_json::to_string(p) {
            println!("{PROGRESS_PREFIX}{json}");
        }
    };
    match run_recorder_with_progress(
        &setup,
        cli.output.as_deref(),
        interval,
        || println!("{READY_LINE}"),
        on_progress,
    ) {
        Ok(summary) => {
            println!("{}", serde_json::to_string(&summary).unwrap_or_default());
            match &summary.recording_error {
                Some(e) => {
                    eprintln!("recorder: error: {e}");
                    ExitCode::from(RECORDING_FAILED_EXIT_CODE)
                }
                None => ExitCode::SUCCESS,
            }
        }
        Err(e) => {
            let code = match e {
                RecorderError::Setup(_) => 2,
                _ => 1,
            };
            eprintln!("recorder: error: {:#}", anyhow::Error::from(e));
            ExitCode::from(code)
        }
    }
}
