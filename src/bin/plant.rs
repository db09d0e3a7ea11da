//! `plant`: the plant emulator process of the HIL set, the run's clock
//! ([`rsm_hil::hil::plant`]). Prints `ready` when its ports exist and, at the end, its
//! report as one JSON line. Exit codes: 0 done (or stopped by SIGINT/SIGTERM), 1 error,
//! 2 bad input, 3 stopped in the safe state.

use std::process::ExitCode;

use clap::Parser;
use rsm_hil::hil::READY_LINE;
use rsm_hil::hil::launcher::SAFE_STATE_EXIT_CODE;
use rsm_hil::hil::plant::{PlantOptions, PlantProcessError, run_plant};
use rsm_hil::hil::setup::{ProcessArgs, ProcessSetup};

/// The plant emulator of the HIL process set: publishes setpoints, measurements, the true
/// state and the deadline monitor's records; applies each actuation over the next period.
#[derive(Debug, Parser)]
#[command(name = "plant", version, long_about = None)]
struct Cli {
    #[command(flatten)]
    common: ProcessArgs,
    /// Cycles to run (default: the scenario's duration at run.rate_hz).
    #[arg(long, value_name = "N")]
    cycles: Option<u64>,
    /// Measurement subscribers to wait for before the first sample: 2 with a recorder,
    /// 1 for a controller alone.
    #[arg(long, value_name = "N", default_value_t = 2)]
    expect_subscribers: usize,
    /// Pid of the controller process: when it has exited, the plant goes to the safe state
    /// at the first missing actuation.
    #[arg(long, value_name = "PID")]
    controller_pid: Option<i32>,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let setup = match ProcessSetup::load(&cli.common) {
        Ok(setup) => setup,
        Err(e) => {
            eprintln!("plant: error: {:#}", anyhow::Error::from(e));
            return ExitCode::from(2);
        }
    };
    let options = PlantOptions {
        cycles: cli.cycles,
        expect_subscribers: cli.expect_subscribers,
        controller_pid: cli.controller_pid,
    };
    match run_plant(&setup, &options, || println!("{READY_LINE}")) {
        Ok(report) => {
            if report.interrupted {
                eprintln!("plant: stopped by a signal after {} cycles", report.cycles);
            }
            println!("{}", serde_json::to_string(&report).unwrap_or_default());
            ExitCode::SUCCESS
        }
        Err(e) => {
            let code = match e {
                PlantProcessError::SafeState { .. } => SAFE_STATE_EXIT_CODE,
                PlantProcessError::Setup(_) | PlantProcessError::Plant(_) => 2,
                _ => 1,
            };
            eprintln!("plant: error: {:#}", anyhow::Error::from(e));
            ExitCode::from(code)
        }
    }
}
