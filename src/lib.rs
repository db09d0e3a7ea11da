//! Library of the `rsm-hil` package: what the CLI, the HIL launcher, replay and the tests
//! share.
//!
//! - [`simulation`]: the lockstep closed loop of plant and controller in one process
//!   (`rsm-hil simulate`, `rsm-hil bench controller`), its per-cycle record and its metrics.
//! - [`hil`]: the HIL process set over iceoryx2 (plant, controller and recorder processes,
//!   the deadline monitor) and the `rsm-hil run` launcher.
//! - [`replay`]: reading recordings with their damage reported, re-running a controller
//!   against recorded inputs, republishing recorded inputs over iceoryx2.
//! - [`report`]: the paper's figures (PNG) and the summary of a recording.
//! - [`sweep`]: campaigns of simulations: sweep plans, trial runs, their report.
//! - [`loader`]: the machine data and the scenario of a configuration, loaded in one way.
//! - [`open_loop`]: the plant emulator driven open loop by dq voltage commands.

pub mod hil;
pub mod loader;
pub mod open_loop;
pub mod replay;
pub mod report;
pub mod simulation;
pub mod sweep;
