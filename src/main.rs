//! `rsm-hil`: the command-line tool of the RSM CS-NMPC HIL process set.
//!
//! Each subcommand lives in its own module under [`commands`]; `main` only parses the
//! arguments, dispatches, and maps errors to exit codes (2 for bad input such as a
//! configuration or data file, 1 for everything else).

mod commands;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Continuous-control-set NMPC of a reluctance synchronous machine, as a HIL process set.
#[derive(Debug, Parser)]
#[command(name = "rsm-hil", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Validate and print configuration files.
    #[command(subcommand)]
    Config(commands::config::ConfigCommand),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Config(command) => commands::config::run(command),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:#}");
            ExitCode::from(commands::exit_code(&err))
        }
    }
}
