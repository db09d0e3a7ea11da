//! Replaying recordings (issue 6).
//!
//! - [`input`]: opening a recording, its damage as warnings ([`open_recording`]), the
//!   configuration stored inside ([`LoadedRecording::stored_config`]).
//! - [`fields`]: the numbers of the controller's outputs a re-run compares.
//! - [`rerun`]: a controller built in-process fed with the recorded measurements and
//!   setpoints, its answers compared with the recorded ones ([`rerun()`]).
//! - [`republish`]: the recorded measurements and setpoints published on the iceoryx2
//!   services of a run, standing in for the plant, with the answers recorded.
//! - [`record`]: an in-process lockstep run written as the recorder writes a lockstep run
//!   (test recordings, the committed reference recording).

pub mod fields;
pub mod input;
pub mod record;
pub mod republish;
pub mod rerun;

pub use input::{LoadedRecording, RecordingInputError, damage_warnings, open_recording};
pub use rerun::{Divergence, FieldDiff, RerunReport, rerun};
