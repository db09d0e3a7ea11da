//! The HIL process set (architecture §1, §2, §6): the `plant`, `controller` and `recorder`
//! processes exchanging [`rsm_ipc`] samples over iceoryx2, the deadline monitor, and the
//! launcher of `rsm-hil run`.
//!
//! # Who publishes what
//!
//! | stream | publisher | subscribers |
//! |---|---|---|
//! | `Setpoint` k | plant (the scenario's [`setpoint_at`](crate::simulation::setpoint_at)), published right before `Measurement` k | controller, recorder |
//! | `Measurement` k | plant | controller, recorder |
//! | `Actuation` k | controller | plant, recorder |
//! | `ControllerState` k | controller (after the preparation) | recorder |
//! | `PlantTruth` k | plant (the true state at the sampling instant of k) | recorder |
//! | `CycleTiming` k | plant (when actuation k arrived or period k+1 started without it) | recorder |
//!
//! The plant publishes the setpoints: it is the clock and it needs the speed reference of
//! each period itself, and publishing setpoint k before measurement k on the same thread
//! means the controller always finds setpoint k when measurement k arrives (deterministic
//! in lockstep).
//!
//! # Start-up handshake
//!
//! Each process prints [`READY_LINE`] on stdout once its ports exist. The launcher starts
//! the recorder, waits for its line, then the controller, waits, then the plant; the plant
//! waits until the controller publishes actuations and its streams have the expected
//! subscribers (controller and recorder) before it takes the first sample.
//!
//! Modules: [`setup`] (common arguments, configuration, real-time options), [`cycle`] (the
//! one plant-side cycle: pacing, plant sides, the loop), [`monitor`]
//! (the deadline monitor's per-cycle decision), [`plant`], [`controller`], [`recorder`],
//! [`liveness`] (watching a peer process), [`launcher`], [`live`] (the optional live view over
//! the Foxglove WebSocket protocol).

pub mod bridge;
pub mod controller;
pub mod cycle;
pub mod endpoint;
pub mod launcher;
pub mod live;
pub mod liveness;
pub mod monitor;
pub mod plant;
pub mod recorder;
pub mod setup;
pub mod streams;

/// The line a process prints on stdout when its ports exist.
pub const READY_LINE: &str = "ready";
