//! Campaigns: parameter sweeps and Monte Carlo studies over `rsm-hil simulate`.
//!
//! - [`plan`]: a sweep file (base configuration, scenarios, controllers, grid and Monte
//!   Carlo axes) becomes a deterministic trial list, JSON lines
//!   `{"id", "index", "seed", "overrides", "config"}`.
//! - [`run`]: trials run as `simulate --set ... --json` does, one (`--index`, for Slurm
//!   arrays and Kubernetes indexed jobs) or all on local threads, each a result line
//!   `{"id", "index", "seed", "overrides", "ok", "error", "metrics", "wall_s", "config"}`;
//!   campaigns resume.
//! - [`report`]: figures and a summary of a results file.

pub mod plan;
pub mod report;
pub mod run;
