//! `bridge`: the plant side of the HIL set when the plant is an I/O board, or an `rsm-hil
//! io-endpoint`, over UDP (wire protocol v1; [`rsm_hil::hil::bridge`]). Publishes setpoints,
//! measurements, the board's truth if it sends one, and the deadline monitor's records on
//! the services the `plant` process would use, and forwards each actuation to the board.
//! Prints `ready` when its ports exist and, at the end, its report as one JSON line. Exit
//! codes: 0 done (or stopped by SIGINT/SIGTERM), 1 error (the board fell silent, a socket
//! failed), 2 bad input (configuration, address, protocol version), 3 the board entered its
//! safe state.

use std::process::ExitCode;

use clap::Parser;
use rsm_hil::hil::READY_LINE;
use rsm_hil::hil::bridge::{BridgeOptions, run_bridge};
use rsm_hil::hil::plant::PlantOptions;
use rsm_hil::hil::setup::{ProcessArgs, ProcessSetup};

/// The UDP bridge to an I/O board: the board is the clock; each cycle starts when its
/// measurement frame arrives.
#[derive(Debug, Parser)]
#[command(name = "bridge", version, long_about = None)]
struct Cli {
    #[command(flatten)]
    common: ProcessArgs,
    /// The board's address HOST:PORT (an I/O board, or `rsm-hil io-endpoint --listen`).
    #[arg(long, value_name = "HOST:PORT")]
    endpoint: String,
    /// Cycles to run (default: the scenario's duration at run.rate_hz).
    #[arg(long, value_name = "N")]
    cycles: Option<u64>,
    /// Measurement subscribers to wait for before the first sample: 2 with a recorder,
    /// 1 for a controller alone.
    #[arg(long, value_name = "N", default_value_t = 2)]
    expect_subscribers: usize,
    /// Pid of the controller process: when it has exited, the bridge tells the board, which
    /// enters its safe state at the first period without an actuation.
    #[arg(long, value_name = "PID")]
    controller_pid: Option<i32>,
    /// Periods without a frame from the board after which the bridge stops with an error
    /// (realtime; lockstep waits 5 s); default `run.bridge.silence_periods`.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
    silence_periods: Option<u64>,
    /// The board's watchdog: periods without a valid frame from the host after which it
    /// enters its safe state; default `run.bridge.watchdog_periods`.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..))]
    watchdog_periods: Option<u32>,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let setup = match ProcessSetup::load(&cli.common) {
        Ok(setup) => setup,
        Err(e) => {
            eprintln!("bridge: error: {:#}", anyhow::Error::from(e));
            return ExitCode::from(2);
        }
    };
    let options = BridgeOptions {
        endpoint: cli.endpoint,
        plant: PlantOptions {
            cycles: cli.cycles,
            expect_subscribers: cli.expect_subscribers,
            controller_pid: cli.controller_pid,
        },
        silence_periods: cli
            .silence_periods
            .unwrap_or(setup.config.run.bridge.silence_periods),
        // The checker bounds the key to 1..=1000000, which fits the frame's u32.
        watchdog_periods: cli
            .watchdog_periods
            .unwrap_or(u32::try_from(setup.config.run.bridge.watchdog_periods).unwrap_or(u32::MAX)),
    };
    match run_bridge(&setup, &options, || println!("{READY_LINE}")) {
        Ok(report) => {
            if report.interrupted {
                eprintln!("bridge: stopped by a signal after {} cycles", report.cycles);
            }
            println!("{}", serde_json::to_string(&report).unwrap_or_default());
            ExitCode::SUCCESS
        }
        Err(e) => {
            let code = e.exit_code();
            eprintln!("bridge: error: {:#}", anyhow::Error::from(e));
            ExitCode::from(code)
        }
    }
}
