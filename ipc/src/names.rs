//! Run ids, the streams of a run and their iceoryx2 service names.
//!
//! Every service name carries the run id (`rsm-hil/<run_id>/<stream>`), so parallel runs and
//! parallel tests never share a service.

use core::fmt::Debug;

use iceoryx2::prelude::ZeroCopySend;

use crate::{
    Actuation, ControllerState, CycleTiming, Measurement, PlantTruth, SampleType, Setpoint,
};

/// Prefix of every service name of this project.
pub const SERVICE_PREFIX: &str = "rsm-hil";

/// Longest accepted run id in bytes; keeps every service name far below iceoryx2's limit of
/// 255 bytes.
pub const MAX_RUN_ID_LEN: usize = 64;

/// Why a run id was rejected.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RunIdError {
    /// The run id is empty.
    #[error("run id is empty")]
    Empty,
    /// The run id is longer than [`MAX_RUN_ID_LEN`] bytes.
    #[error("run id `{run_id}` is {len} bytes long, at most {max} are allowed")]
    TooLong {
        /// The rejected run id.
        run_id: String,
        /// Its length in bytes.
        len: usize,
        /// [`MAX_RUN_ID_LEN`].
        max: usize,
    },
    /// The run id has a character other than ASCII letters, digits, `-`, `_` and `.`.
    #[error(
        "run id `{run_id}` contains `{character}`; allowed are ASCII letters, digits, `-`, `_` and `.`"
    )]
    InvalidCharacter {
        /// The rejected run id.
        run_id: String,
        /// The first character that is not allowed.
        character: char,
    },
}

/// Identifies one run of the process set; part of every service name of the run.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct RunId(String);

impl RunId {
    /// Validates a run id: 1 to [`MAX_RUN_ID_LEN`] bytes of ASCII letters, digits, `-`, `_`, `.`.
    pub fn new(run_id: &str) -> Result<Self, RunIdError> {
        if run_id.is_empty() {
            return Err(RunIdError::Empty);
        }
        if run_id.len() > MAX_RUN_ID_LEN {
            return Err(RunIdError::TooLong {
                run_id: run_id.to_owned(),
                len: run_id.len(),
                max: MAX_RUN_ID_LEN,
            });
        }
        if let Some(character) = run_id
            .chars()
            .find(|c| !(c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.')))
        {
            return Err(RunIdError::InvalidCharacter {
                run_id: run_id.to_owned(),
                character,
            });
        }
        Ok(Self(run_id.to_owned()))
    }

    /// A run id unique on this machine: process id and CLOCK_REALTIME in ns, plus a counter
    /// for several ids created by one process in the same nanosecond.
    pub fn unique() -> Self {
        use std::sync::atomic::{AtomicU64, Ordering};
        static COUNTER: AtomicU64 = AtomicU64::new(0);
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos());
        let count = COUNTER.fetch_add(1, Ordering::Relaxed);
        Self(format!("{}-{nanos}-{count}", std::process::id()))
    }

    /// The run id as text.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl core::fmt::Display for RunId {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(&self.0)
    }
}

/// The publish-subscribe streams of a run; each carries one sample type.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Stream {
    /// [`Measurement`], plant -> controller, real-time.
    Measurement,
    /// [`Actuation`], controller -> plant, real-time.
    Actuation,
    /// [`Setpoint`], scenario -> plant and controller, real-time.
    Setpoint,
    /// [`ControllerState`], controller -> recorder, telemetry.
    ControllerState,
    /// [`PlantTruth`], plant -> recorder, telemetry.
    PlantTruth,
    /// [`CycleTiming`], plant -> recorder (deadline monitor), telemetry.
    CycleTiming,
}

impl Stream {
    /// Every stream, in a fixed order.
    pub const ALL: [Stream; 6] = [
        Stream::Measurement,
        Stream::Actuation,
        Stream::Setpoint,
        Stream::ControllerState,
        Stream::PlantTruth,
        Stream::CycleTiming,
    ];

    /// Short name, the last part of the service name and the MCAP topic.
    pub const fn name(self) -> &'static str {
        match self {
            Stream::Measurement => "measurement",
            Stream::Actuation => "actuation",
            Stream::Setpoint => "setpoint",
            Stream::ControllerState => "controller_state",
            Stream::PlantTruth => "plant_truth",
            Stream::CycleTiming => "cycle_timing",
        }
    }

    /// The event direction that signals a new sample of this stream, for the streams a
    /// real-time loop waits for.
    pub const fn event_direction(self) -> Option<EventDirection> {
        match self {
            Stream::Measurement => Some(EventDirection::PlantToController),
            Stream::Actuation => Some(EventDirection::ControllerToPlant),
            _ => None,
        }
    }
}

/// A sample type carried by exactly one [`Stream`].
pub trait StreamSample: SampleType + ZeroCopySend + Debug {
    /// The stream that carries this type.
    const STREAM: Stream;
}

impl StreamSample for Measurement {
    const STREAM: Stream = Stream::Measurement;
}
impl StreamSample for Actuation {
    const STREAM: Stream = Stream::Actuation;
}
impl StreamSample for Setpoint {
    const STREAM: Stream = Stream::Setpoint;
}
impl StreamSample for ControllerState {
    const STREAM: Stream = Stream::ControllerState;
}
impl StreamSample for PlantTruth {
    const STREAM: Stream = Stream::PlantTruth;
}
impl StreamSample for CycleTiming {
    const STREAM: Stream = Stream::CycleTiming;
}

/// Direction of an event service (the wake-up signal of the `event` wait strategy).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum EventDirection {
    /// The plant signals a new measurement to the controller.
    PlantToController,
    /// The controller signals a new actuation to the plant.
    ControllerToPlant,
}

impl EventDirection {
    /// Short name, the last part of the event service name.
    pub const fn name(self) -> &'static str {
        match self {
            EventDirection::PlantToController => "plant-to-controller",
            EventDirection::ControllerToPlant => "controller-to-plant",
        }
    }
}

/// The service names of one run: `rsm-hil/<run_id>/<stream>` for the publish-subscribe
/// services and `rsm-hil/<run_id>/event/<direction>` for the event services.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceNames {
    run_id: RunId,
}

impl ServiceNames {
    /// The names of run `run_id`.
    pub fn new(run_id: RunId) -> Self {
        Self { run_id }
    }

    /// The run id these names belong to.
    pub fn run_id(&self) -> &RunId {
        &self.run_id
    }

    /// Service name of a stream.
    pub fn stream(&self, stream: Stream) -> String {
        format!("{SERVICE_PREFIX}/{}/{}", self.run_id, stream.name())
    }

    /// Service name of an event direction.
    pub fn event(&self, direction: EventDirection) -> String {
        format!(
            "{SERVICE_PREFIX}/{}/event/{}",
            self.run_id,
            direction.name()
        )
    }

    /// `rsm-hil/<run_id>/measurement`.
    pub fn measurement(&self) -> String {
        self.stream(Stream::Measurement)
    }

    /// `rsm-hil/<run_id>/actuation`.
    pub fn actuation(&self) -> String {
        self.stream(Stream::Actuation)
    }

    /// `rsm-hil/<run_id>/setpoint`.
    pub fn setpoint(&self) -> String {
        self.stream(Stream::Setpoint)
    }

    /// `rsm-hil/<run_id>/controller_state`.
    pub fn controller_state(&self) -> String {
        self.stream(Stream::ControllerState)
    }

    /// `rsm-hil/<run_id>/plant_truth`.
    pub fn plant_truth(&self) -> String {
        self.stream(Stream::PlantTruth)
    }

    /// `rsm-hil/<run_id>/cycle_timing`.
    pub fn cycle_timing(&self) -> String {
        self.stream(Stream::CycleTiming)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn service_names_carry_the_run_id() -> Result<(), RunIdError> {
        let names = ServiceNames::new(RunId::new("run-7")?);
        assert_eq!(names.measurement(), "rsm-hil/run-7/measurement");
        assert_eq!(names.actuation(), "rsm-hil/run-7/actuation");
        assert_eq!(names.setpoint(), "rsm-hil/run-7/setpoint");
        assert_eq!(names.controller_state(), "rsm-hil/run-7/controller_state");
        assert_eq!(names.plant_truth(), "rsm-hil/run-7/plant_truth");
        assert_eq!(names.cycle_timing(), "rsm-hil/run-7/cycle_timing");
        assert_eq!(
            names.event(EventDirection::PlantToController),
            "rsm-hil/run-7/event/plant-to-controller"
        );
        Ok(())
    }

    #[test]
    fn run_ids_are_validated() {
        assert_eq!(RunId::new(""), Err(RunIdError::Empty));
        assert!(matches!(
            RunId::new(&"x".repeat(MAX_RUN_ID_LEN + 1)),
            Err(RunIdError::TooLong { len: 65, .. })
        ));
        assert!(matches!(
            RunId::new("a/b"),
            Err(RunIdError::InvalidCharacter { character: '/', .. })
        ));
        assert!(RunId::new(&"x".repeat(MAX_RUN_ID_LEN)).is_ok());
        assert!(RunId::new("2024-01-01_12.00").is_ok());
    }

    #[test]
    fn unique_run_ids_differ_and_are_valid() -> Result<(), RunIdError> {
        let a = RunId::unique();
        let b = RunId::unique();
        assert_ne!(a, b);
        RunId::new(a.as_str())?;
        Ok(())
    }

    #[test]
    fn every_stream_has_a_distinct_name() {
        let mut names: Vec<_> = Stream::ALL.iter().map(|s| s.name()).collect();
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), Stream::ALL.len());
    }
}
