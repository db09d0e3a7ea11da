//! `recorder`: the recorder process of the HIL set ([`rsm_hil::hil::recorder`]). Prints
//! `ready` when it subscribes to every stream and, at the end, its summary as one JSON
//! line. Exit codes: 0 done, 1 error, 2 bad input.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use rsm_hil::hil::READY_LINE;
use rsm_hil::hil::recorder::{RecorderError, run_recorder};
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
    match run_recorder(&setup, cli.output.as_deref(), || println!("{READY_LINE}")) {
        Ok(summary) => {
            println!("{}", serde_json::to_string(&summary).unwrap_or_default());
            ExitCode::SUCCESS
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
