//! `live`: the live view of the HIL set ([`rsm_hil::hil::live`]): every stream over the
//! Foxglove WebSocket protocol. Prints the address to open on stderr, `ready` on stdout once
//! it subscribes to every stream and listens, and at the end its report on stderr. Exit
//! codes: 0 done, 1 error, 2 bad input.

use std::net::SocketAddr;
use std::process::ExitCode;

use clap::Parser;
use rsm_hil::hil::READY_LINE;
use rsm_hil::hil::live::{
    DEFAULT_LIVE_ADDRESS, LIVE_NAME, LIVE_REPORT_PREFIX, LiveError, app_url, run_live,
};
use rsm_hil::hil::setup::{ProcessArgs, ProcessSetup};

/// The live view of the HIL process set: the streams of the run as Foxglove WebSocket
/// channels (the recording's topics, schemas and CDR bytes).
#[derive(Debug, Parser)]
#[command(name = "live", version, long_about = None)]
struct Cli {
    #[command(flatten)]
    common: ProcessArgs,
    /// Address to listen on, ADDR:PORT (port 0: a free port).
    #[arg(long, value_name = "ADDR:PORT", default_value = DEFAULT_LIVE_ADDRESS)]
    listen: SocketAddr,
    /// Send every N-th sample (by seq) of every stream.
    #[arg(long, value_name = "N", default_value_t = 1)]
    decimate: u64,
    /// Print `ready` only once a viewer subscribes to a channel (the launcher starts the
    /// run then).
    #[arg(long)]
    wait_for_viewer: bool,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let setup = match ProcessSetup::load(&cli.common) {
        Ok(setup) => setup,
        Err(e) => {
            eprintln!("{LIVE_NAME}: error: {:#}", anyhow::Error::from(e));
            return ExitCode::from(2);
        }
    };
    let wait = cli.wait_for_viewer;
    let on_listening = |address: SocketAddr| {
        eprintln!("live view: ws://{address}  open {}", app_url(address));
        if wait {
            eprintln!("live view: the run starts once a viewer subscribes (Ctrl-C to cancel)");
        }
    };
    let on_ready = || println!("{READY_LINE}");
    match run_live(
        &setup,
        cli.listen,
        cli.decimate,
        wait,
        on_listening,
        on_ready,
    ) {
        Ok(report) => {
            eprintln!(
                "{LIVE_REPORT_PREFIX}{}",
                serde_json::to_string(&report).unwrap_or_default()
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            let code = match e {
                LiveError::Setup(_) | LiveError::Decimate => 2,
                _ => 1,
            };
            eprintln!("{LIVE_NAME}: error: {:#}", anyhow::Error::from(e));
            ExitCode::from(code)
        }
    }
}
