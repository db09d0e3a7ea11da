//! `rsm-hil io-endpoint`: the plant emulator behind the wire, standing in for an I/O board
//! ([`rsm_hil::hil::endpoint`]). Prints `ready` once it listens and, at the end, its report
//! as one JSON line. Exit codes: 0 the host ended the session (or SIGINT/SIGTERM), 1 error,
//! 2 bad input, 3 stopped in the safe state.

use std::net::SocketAddr;
use std::process::ExitCode;

use clap::Args;
use rsm_hil::hil::READY_LINE;
use rsm_hil::hil::endpoint::{EndpointError, run_endpoint};
use rsm_hil::hil::launcher::SAFE_STATE_EXIT_CODE;
use rsm_hil::hil::plant::PlantProcessError;
use rsm_hil::hil::setup::{ProcessArgs, ProcessSetup};

/// Arguments of `rsm-hil io-endpoint`.
#[derive(Debug, Args)]
pub struct IoEndpointArgs {
    /// Configuration (the plant's model) and a run id (only a name here: the endpoint uses
    /// no iceoryx2 service).
    #[command(flatten)]
    pub common: ProcessArgs,
    /// UDP address to listen on, ADDR:PORT (e.g. 0.0.0.0:47000 to serve another host).
    #[arg(long, value_name = "ADDR:PORT")]
    pub listen: SocketAddr,
}

/// Runs `rsm-hil io-endpoint`; returns the process exit code.
pub fn run(args: IoEndpointArgs) -> ExitCode {
    let setup = match ProcessSetup::load(&args.common) {
        Ok(setup) => setup,
        Err(e) => {
            eprintln!("io-endpoint: error: {:#}", anyhow::Error::from(e));
            return ExitCode::from(2);
        }
    };
    match run_endpoint(&setup, args.listen, || println!("{READY_LINE}")) {
        Ok(report) => {
            // A closed stdout (nobody reads the report) is no failure of the endpoint.
            use std::io::Write as _;
            let line = serde_json::to_string(&report).unwrap_or_default();
            let _ = writeln!(std::io::stdout(), "{line}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            let code = match &e {
                EndpointError::Plant(PlantProcessError::SafeState { .. }) => SAFE_STATE_EXIT_CODE,
                EndpointError::Bind { .. } | EndpointError::Plant(PlantProcessError::Plant(_)) => 2,
                _ => 1,
            };
            eprintln!("io-endpoint: error: {:#}", anyhow::Error::from(e));
            ExitCode::from(code)
        }
    }
}
