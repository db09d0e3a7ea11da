//! `controller`: the current-controller process of the HIL set
//! ([`rsm_hil::hil::controller`]). Prints `ready` when its ports exist and, at the end, its
//! report as one JSON line. Exit codes: 0 stopped (signal, or the plant is gone), 1 error,
//! 2 bad input.

use std::process::ExitCode;

use clap::Parser;
use rsm_hil::hil::READY_LINE;
use rsm_hil::hil::controller::{ControllerProcessError, run_controller};
use rsm_hil::hil::setup::{ProcessArgs, ProcessSetup};

/// The current controller (NMPC or PI, `controller.kind`) of the HIL process set: answers
/// each measurement with an actuation, then prepares the next sample.
#[derive(Debug, Parser)]
#[command(name = "controller", version, long_about = None)]
struct Cli {
    #[command(flatten)]
    common: ProcessArgs,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let setup = match ProcessSetup::load(&cli.common) {
        Ok(setup) => setup,
        Err(e) => {
            eprintln!("controller: error: {:#}", anyhow::Error::from(e));
            return ExitCode::from(2);
        }
    };
    match run_controller(&setup, || println!("{READY_LINE}")) {
        Ok(report) => {
            println!("{}", serde_json::to_string(&report).unwrap_or_default());
            ExitCode::SUCCESS
        }
        Err(e) => {
            let code = match e {
                ControllerProcessError::Setup(_) | ControllerProcessError::Controller(_) => 2,
                ControllerProcessError::Ipc(_) => 1,
            };
            eprintln!("controller: error: {:#}", anyhow::Error::from(e));
            ExitCode::from(code)
        }
    }
}
