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
    /// Fit the grey-box flux model (eqs. 4-8) to the FEM maps (eq. 9).
    ///
    /// Fits Psi_d and Psi_q independently on the FEM grid by Levenberg-Marquardt with the
    /// exact parameter Jacobian, from 24 deterministic starts per axis, with the bounds
    /// c0, c1, c2 >= 0 (monotone in the own current). Prints theta_d and theta_q as
    /// (c0 [Wb*A], c1 [1/A], c2 [H], sigma [A]), the RMS and largest absolute error per axis
    /// over the grid, iterations, gradient norms and active bounds, and checks on a 401 x 401
    /// grid over the table that L_dd, L_qq and det(d psi / d i) are positive, so that
    /// psi = Psi(i) has a unique solution there. Exits with an error, writing nothing, if a
    /// fit did not converge or the check fails.
    FitFlux(commands::fit_flux::FitFluxArgs),
    /// Print the MTPA table (minimum-current operating points per torque) of the FEM map.
    ///
    /// For each of N torques evenly spaced over [-NM, NM]: the current of least magnitude
    /// that produces exactly that torque (eq. 2) on the C1-smooth (bicubic Hermite) FEM
    /// flux map, with i_d >= 0, and its flux psi(i). Found by constrained optimisation (the
    /// torque equation solved exactly along each current angle, the optimality condition
    /// "i parallel to grad m" solved by Brent's method), not by a grid search.
    Mtpa(commands::mtpa::MtpaArgs),
    /// Print the voltage-limited speed (eqs. 19-20) of the MTPA point of a torque.
    ///
    /// Computes the MTPA point of the torque on the smooth FEM map, its flux
    /// psi_ref = psi(i_ref), the largest electrical speed omega with
    /// |R_s i_ref + omega J psi_ref| <= u_dc/sqrt(3) (eq. 19; the larger root of eq. 20) and
    /// omega_m* = omega / n_p.
    SpeedLimit(commands::speed_limit::SpeedLimitArgs),
    /// The plant emulator on its own (model validation).
    #[command(subcommand)]
    Plant(commands::plant::PlantCommand),
    /// Run plant and controller in lockstep in one process over a scenario.
    ///
    /// The plant emulator and the current controller run cycle by cycle with the
    /// one-period actuation delay (eq. 11): measurement k -> controller feedback ->
    /// actuation applied over period k+1, then the controller's preparation. Prints a
    /// summary (current tracking error against the MTPA reference, voltage-limit
    /// violations, solver failures, compute time, and per torque step the settling time,
    /// steady-state error and voltage saturation), or JSON with --json; --csv writes every
    /// cycle.
    Simulate(commands::simulate::SimulateArgs),
    /// Benchmarks.
    #[command(subcommand)]
    Bench(commands::bench::BenchCommand),
    /// Replay a recording: republish its inputs to a live controller, or re-run a
    /// controller in-process against them (--rerun) and compare with what was recorded.
    Replay(commands::replay::ReplayArgs),
    /// Draw the paper's figures (PNG) of a recording and write its summary.json.
    Report(commands::report::ReportArgs),
    /// Run the HIL process set: plant, controller and recorder as separate processes.
    ///
    /// Starts the three processes over iceoryx2 on a fresh run id, waits until all are
    /// connected, runs the scenario (realtime: the plant wakes at absolute deadlines of
    /// 1/rate_hz; lockstep: it waits for each actuation), stops them and prints the cycles,
    /// deadline misses, turnaround p50/p99/p99.9/max with its breakdown, the tracking error
    /// and the recording. Exits non-zero naming the process if one of them fails.
    Run(commands::run::RunArgs),
    /// Campaigns: plan a sweep file into trials, run them (one or all, resumable), report.
    #[command(subcommand)]
    Sweep(commands::sweep::SweepCommand),
    /// The plant emulator behind the wire: an I/O board stand-in for `run --plant bridge`.
    ///
    /// Listens on a UDP address for a bridge's HELLO (wire protocol v1,
    /// docs/wire-protocol.md), then runs the plant emulator of the configuration as a board
    /// would: realtime, it owns the period clock and applies each actuation that arrived
    /// before the update instant over the next period (else holds or zeroes it); lockstep, it
    /// waits for each actuation. It enters the safe state (zero vector, load-machine torque
    /// off) on its own watchdog. Runnable on another host.
    IoEndpoint(commands::io_endpoint::IoEndpointArgs),
    /// A UDP relay with seeded impairments, for testing a bridge and a board.
    ///
    /// Relays datagrams between a host (which sends to --listen) and a board (--forward),
    /// dropping, duplicating, reordering, delaying or corrupting them with the given
    /// probabilities, decided per datagram from --seed (the same seed gives the same
    /// decisions). Prints the counts of each impairment per direction as JSON at the end
    /// (SIGINT/SIGTERM or --duration-s). The kernel's netem is not needed.
    Impair(rsm_impair::ImpairArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Config(command) => commands::config::run(command),
        Command::FitFlux(args) => commands::fit_flux::run(args),
        Command::Mtpa(args) => commands::mtpa::run(args),
        Command::SpeedLimit(args) => commands::speed_limit::run(args),
        Command::Plant(command) => commands::plant::run(command),
        Command::Simulate(args) => commands::simulate::run(args),
        Command::Bench(command) => commands::bench::run(command),
        Command::Run(args) => commands::run::run(args),
        Command::Replay(args) => commands::replay::run(args),
        Command::Report(args) => commands::report::run(args),
        Command::Sweep(command) => commands::sweep::run(command),
        Command::IoEndpoint(args) => return commands::io_endpoint::run(args),
        Command::Impair(args) => return commands::impair(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:#}");
            ExitCode::from(commands::exit_code(&err))
        }
    }
}
