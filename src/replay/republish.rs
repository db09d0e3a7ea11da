//! Republishing a recording's inputs on the iceoryx2 services of a run, standing in for
//! the plant, so that a live `controller` process (another build or configuration) runs
//! against them; what it answers is recorded to a new MCAP file.
//!
//! # One cycle, as the plant does it
//!
//! For each recorded measurement in `seq` order: the recorded setpoint of the same `seq` is
//! published, then the measurement, then the plant-to-controller event is notified (the
//! `event` wait strategy). Samples are published as recorded (their `t_sample_ns` is the
//! original run's clock). Pacing:
//!
//! - [`Pacing::Speed`]: measurement k is published at `start + (t_k - t_0) / speed` on
//!   CLOCK_MONOTONIC (absolute sleeps; a late wake-up does not shift later samples), with
//!   `t_k` the recorded sampling instant; answers are not waited for.
//! - [`Pacing::AsFastAsPossible`]: measurement k+1 is published once actuation k has
//!   arrived (lockstep), or after the answer timeout (then counted as unanswered).
//!
//! # Recording the answers
//!
//! With a record path, a recorder thread (its own node, subscribers of the recorder role
//! with their deep buffers) writes every measurement, setpoint, actuation and controller
//! state it receives, with the receive instant (CLOCK_MONOTONIC) as log time, and the
//! configuration stored in the replayed recording as `config.toml` (the live controller's
//! own configuration is not known here). It never holds up the publishing loop: the two
//! threads share nothing but a stop flag.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::thread;
use std::time::Duration;

use rsm_ipc::clock::sleep_until_ns;
use rsm_ipc::names::EventDirection;
use rsm_ipc::{
    Actuation, IpcNode, Measurement, RunId, ServiceNames, Setpoint, Stream, Subscriber,
    SubscriberRole, Wake, monotonic_now_ns,
};
use rsm_recordings::writer::CreateError;
use rsm_recordings::{RecordingInfo, RecordingWriter, WriterOptions, WrittenCounts};

use super::input::{LoadedRecording, RecordingInputError};
use crate::hil::recorder::{RecordingFailure, RecordingFile};
use crate::hil::setup::{IpcError, from_ipc_errors};
use crate::hil::streams::{SamplePorts, Subscriptions};

/// How fast the samples are republished.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pacing {
    /// At the recorded timing divided by this factor (finite, > 0).
    Speed(f64),
    /// Lockstep with the controller's answers.
    AsFastAsPossible,
}

/// Settings of a republish.
#[derive(Debug, Clone)]
pub struct RepublishOptions {
    /// Pacing.
    pub pacing: Pacing,
    /// Run id of the services.
    pub run_id: RunId,
    /// Where to record the answers, if anywhere.
    pub record: Option<PathBuf>,
    /// How long to wait for the controller to connect, and for each answer in lockstep.
    pub timeout: Duration,
}

impl RepublishOptions {
    /// Checked options: `speed` finite and > 0, `timeout_s` finite, > 0 and < 1e6.
    pub fn new(
        pacing: Pacing,
        run_id: RunId,
        record: Option<PathBuf>,
        timeout_s: f64,
    ) -> Result<Self, RepublishError> {
        if let Pacing::Speed(speed) = pacing
            && !(speed.is_finite() && speed > 0.0)
        {
            return Err(RepublishError::Argument(format!(
                "--speed {speed}: must be finite and > 0"
            )));
        }
        if !(timeout_s.is_finite() && timeout_s > 0.0 && timeout_s < 1e6) {
            return Err(RepublishError::Argument(format!(
                "--timeout-s {timeout_s}: must be finite, > 0 and < 1e6"
            )));
        }
        Ok(Self {
            pacing,
            run_id,
            record,
            timeout: Duration::from_secs_f64(timeout_s),
        })
    }
}

/// Failure of a republish.
#[derive(Debug, thiserror::Error)]
pub enum RepublishError {
    /// An option is invalid.
    #[error("{0}")]
    Argument(String),
    /// The recording lacks what a republish needs.
    #[error(transparent)]
    Input(#[from] RecordingInputError),
    /// An iceoryx2 operation failed (the node, a port, the wake-up of the controller,
    /// publishing, receiving, notifying).
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// No controller connected in time.
    #[error(
        "no controller connected to run id {run_id} within {timeout_s} s (a controller \
         subscribes to measurements and publishes actuations; start it with --run-id {run_id})"
    )]
    NoController {
        /// The run id.
        run_id: String,
        /// The timeout in s.
        timeout_s: f64,
    },
    /// The answer recording could not be started.
    #[error(transparent)]
    RecordCreate(#[from] CreateError),
    /// A message could not be recorded, or the answer recording could not be finished.
    #[error(transparent)]
    Record(#[from] RecordingFailure),
    /// The recorder thread failed to start or panicked.
    #[error("the recorder thread of the republish failed: {0}")]
    RecorderThread(String),
}

from_ipc_errors!(RepublishError);

/// What a republish did.
#[derive(Debug, Clone, PartialEq)]
pub struct RepublishSummary {
    /// Run id of the services.
    pub run_id: String,
    /// Measurements published.
    pub published: u64,
    /// Measurements whose actuation (same `seq`) arrived at the publishing loop.
    pub answered: u64,
    /// Measurements whose actuation never arrived at the publishing loop.
    pub unanswered: u64,
    /// Wall-clock duration in s.
    pub duration_s: f64,
    /// The answer recording and what it holds.
    pub recorded: Option<(PathBuf, WrittenCounts)>,
}

impl fmt::Display for RepublishSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "run id:      {}", self.run_id)?;
        writeln!(f, "published:   {} measurements", self.published)?;
        writeln!(f, "answered:    {} actuations", self.answered)?;
        writeln!(f, "unanswered:  {}", self.unanswered)?;
        write!(f, "duration:    {:.3} s", self.duration_s)?;
        if let Some((path, counts)) = &self.recorded {
            write!(
                f,
                "\nrecording:   {} ({} messages)",
                path.display(),
                counts.total()
            )?;
        }
        Ok(())
    }
}

/// How long the recorder goes on after the last answer, for the last controller state
/// (published after the preparation that follows the last actuation).
const STATE_GRACE: Duration = Duration::from_millis(50);
/// Poll interval of the loops that wait for a peer.
const POLL: Duration = Duration::from_micros(20);
/// Longest wait for the answer to the last measurement in the paced mode.
const LAST_ANSWER_WAIT_NS: u64 = 200_000_000;

/// The publishing ports: the plant side's sample ports (without true states) and the
/// answers.
struct Ports {
    samples: SamplePorts,
    actuations: Subscriber<Actuation>,
}

/// Republishes the inputs of `loaded` (module documentation).
pub fn republish(
    loaded: &LoadedRecording,
    options: &RepublishOptions,
) -> Result<RepublishSummary, RepublishError> {
    republish_with_progress(loaded, options, &mut |_| {})
}

/// Measurements between two calls of a republish's progress callback.
pub const REPUBLISH_PROGRESS_SAMPLES: u64 = 400;

/// [`republish`], calling `on_progress` with the measurements published so far, out of
/// [`RepublishProgress::total`], every [`REPUBLISH_PROGRESS_SAMPLES`] and at the end (the
/// status line of `rsm-hil replay`).
pub fn republish_with_progress(
    loaded: &LoadedRecording,
    options: &RepublishOptions,
    on_progress: &mut dyn FnMut(RepublishProgress),
) -> Result<RepublishSummary, RepublishError> {
    loaded.require(Stream::Measurement, "a republish")?;
    let mut measurements: Vec<Measurement> = loaded.recording.samples::<Measurement>().collect();
    measurements.sort_by_key(|m| m.seq);
    let setpoints: BTreeMap<u64, Setpoint> = loaded
        .recording
        .samples::<Setpoint>()
        .map(|s| (s.seq, s))
        .collect();

    let names = ServiceNames::new(options.run_id.clone());
    let node = IpcNode::new("replay", names.clone())?;
    let ports = Ports {
        // The controller's strategy is its own configuration's: wake both ways.
        samples: SamplePorts::new(
            &node,
            Wake::both(&node, EventDirection::PlantToController)?,
            false,
        )?,
        // A deep buffer: in the paced mode the answers are drained between publications, and
        // a one-sample buffer would let answer k+1 overwrite answer k before it is counted.
        actuations: node.subscriber::<Actuation>(SubscriberRole::Recorder)?,
    };

    let stop = Arc::new(AtomicBool::new(false));
    let recorder = match &options.record {
        Some(path) => {
            let info = RecordingInfo {
                run_id: options.run_id.as_str().to_owned(),
                config_toml: loaded.recording.config_toml.clone().unwrap_or_default(),
            };
            Some(start_recorder(
                path.clone(),
                info,
                names,
                Arc::clone(&stop),
            )?)
        }
        None => None,
    };
    let result = publish_all(
        &measurements,
        &setpoints,
        options,
        &ports,
        recorder.is_some(),
        on_progress,
    );
    if recorder.is_some() {
        thread::sleep(STATE_GRACE);
    }
    stop.store(true, Ordering::Release);
    let recorded = match recorder {
        Some(handle) => Some(
            handle
                .join()
                .map_err(|_| RepublishError::RecorderThread("it panicked".to_owned()))??,
        ),
        None => None,
    };
    let (answered, duration_s) = result?;
    let published = measurements.len() as u64;
    Ok(RepublishSummary {
        run_id: options.run_id.as_str().to_owned(),
        published,
        answered,
        unanswered: published - answered,
        duration_s,
        recorded,
    })
}

/// How far a republish is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RepublishProgress {
    /// Measurements published.
    pub published: u64,
    /// Measurements answered by the controller so far.
    pub answered: u64,
    /// Measurements of the recording.
    pub total: u64,
}

/// The publishing loop: (measurements answered, duration in s).
fn publish_all(
    measurements: &[Measurement],
    setpoints: &BTreeMap<u64, Setpoint>,
    options: &RepublishOptions,
    ports: &Ports,
    with_recorder: bool,
    on_progress: &mut dyn FnMut(RepublishProgress),
) -> Result<(u64, f64), RepublishError> {
    let timeout_ns = u64::try_from(options.timeout.as_nanos()).unwrap_or(u64::MAX);
    // Wait until the controller (and the recorder thread) are connected: measurements have
    // their subscribers and actuations a publisher.
    let wanted_subscribers = 1 + usize::from(with_recorder);
    let connect_deadline = monotonic_now_ns().saturating_add(timeout_ns);
    while ports.samples.measurement_subscribers() < wanted_subscribers
        || ports.actuations.publisher_count() < 1
    {
        if monotonic_now_ns() > connect_deadline {
            return Err(RepublishError::NoController {
                run_id: options.run_id.as_str().to_owned(),
                timeout_s: options.timeout.as_secs_f64(),
            });
        }
        thread::sleep(Duration::from_millis(1));
    }

    let start_ns = monotonic_now_ns();
    let t0_ns = measurements.first().map_or(0, |m| m.t_sample_ns);
    let mut answered = BTreeSet::new();
    let total = measurements.len() as u64;
    for (published, measurement) in (0_u64..).zip(measurements) {
        if published.is_multiple_of(REPUBLISH_PROGRESS_SAMPLES) {
            on_progress(RepublishProgress {
                published,
                answered: answered.len() as u64,
                total,
            });
        }
        if let Pacing::Speed(speed) = options.pacing {
            let offset_ns = measurement.t_sample_ns.saturating_sub(t0_ns) as f64 / speed;
            sleep_until_ns(start_ns.saturating_add(offset_ns as u64));
        }
        ports
            .samples
            .publish(setpoints.get(&measurement.seq), None, measurement)?;
        if options.pacing == Pacing::AsFastAsPossible {
            let deadline = monotonic_now_ns().saturating_add(timeout_ns);
            wait_for_answer(&ports.actuations, &mut answered, measurement.seq, deadline)?;
        } else {
            drain_answers(&ports.actuations, &mut answered)?;
        }
    }
    let last_seq = measurements.last().map_or(0, |m| m.seq);
    let deadline = monotonic_now_ns().saturating_add(timeout_ns.min(LAST_ANSWER_WAIT_NS));
    wait_for_answer(&ports.actuations, &mut answered, last_seq, deadline)?;
    on_progress(RepublishProgress {
        published: total,
        answered: answered.len() as u64,
        total,
    });
    let duration_s = monotonic_now_ns().saturating_sub(start_ns) as f64 * 1e-9;
    let count = measurements
        .iter()
        .filter(|m| answered.contains(&m.seq))
        .count() as u64;
    Ok((count, duration_s))
}

/// Receives actuations until the one answering `seq` has arrived or `deadline_ns` passed.
fn wait_for_answer(
    actuations: &Subscriber<Actuation>,
    answered: &mut BTreeSet<u64>,
    seq: u64,
    deadline_ns: u64,
) -> Result<(), RepublishError> {
    loop {
        drain_answers(actuations, answered)?;
        if answered.contains(&seq) || monotonic_now_ns() >= deadline_ns {
            return Ok(());
        }
        thread::sleep(POLL);
    }
}

fn drain_answers(
    actuations: &Subscriber<Actuation>,
    answered: &mut BTreeSet<u64>,
) -> Result<(), RepublishError> {
    while let Some(actuation) = actuations.receive()? {
        answered.insert(actuation.seq);
    }
    Ok(())
}

type RecorderHandle = thread::JoinHandle<Result<(PathBuf, WrittenCounts), RepublishError>>;

/// Starts the recorder thread; returns once its subscribers exist.
fn start_recorder(
    path: PathBuf,
    info: RecordingInfo,
    names: ServiceNames,
    stop: Arc<AtomicBool>,
) -> Result<RecorderHandle, RepublishError> {
    let (ready_tx, ready_rx) = mpsc::channel::<Result<(), RepublishError>>();
    let handle = thread::Builder::new()
        .name("replay-recorder".to_owned())
        .spawn(move || record_answers(path, info, names, stop, ready_tx))
        .map_err(|e| RepublishError::RecorderThread(e.to_string()))?;
    match ready_rx.recv() {
        Ok(Ok(())) => Ok(handle),
        Ok(Err(e)) => Err(e),
        Err(_) => match handle.join() {
            Ok(Err(e)) => Err(e),
            _ => Err(RepublishError::RecorderThread(
                "it stopped before it was ready".to_owned(),
            )),
        },
    }
}

/// The streams the recorder thread records: the republished inputs and the answers.
const RECORDED_STREAMS: [Stream; 4] = [
    Stream::Setpoint,
    Stream::Measurement,
    Stream::Actuation,
    Stream::ControllerState,
];

/// The recorder thread's subscriptions and file.
struct RecorderParts {
    _node: IpcNode,
    inputs: Subscriptions<RecordingFile>,
    file: RecordingFile,
}

fn recorder_parts(
    path: &std::path::Path,
    info: &RecordingInfo,
    names: ServiceNames,
) -> Result<RecorderParts, RepublishError> {
    let node = IpcNode::new("replay-recorder", names)?;
    Ok(RecorderParts {
        inputs: Subscriptions::new(&node, SubscriberRole::Recorder, &RECORDED_STREAMS)?,
        file: RecordingFile::new(
            path.to_path_buf(),
            RecordingWriter::create(path, info, &WriterOptions::default())?,
        ),
        _node: node,
    })
}

fn record_answers(
    path: PathBuf,
    info: RecordingInfo,
    names: ServiceNames,
    stop: Arc<AtomicBool>,
    ready: mpsc::Sender<Result<(), RepublishError>>,
) -> Result<(PathBuf, WrittenCounts), RepublishError> {
    let mut parts = match recorder_parts(&path, &info, names) {
        Ok(parts) => {
            // The caller waits for this message; if it is gone nobody is left to tell.
            let _ = ready.send(Ok(()));
            parts
        }
        Err(e) => {
            let _ = ready.send(Err(e));
            return Err(RepublishError::RecorderThread(
                "its setup failed (reported above)".to_owned(),
            ));
        }
    };
    loop {
        // The flag is read before draining, so everything published before it was set is
        // drained once more after.
        let stopping = stop.load(Ordering::Acquire);
        let n = parts.inputs.drain_into(&mut parts.file)?;
        if let Some(failure) = parts.file.failure() {
            return Err(RepublishError::Record(failure.clone()));
        }
        if stopping {
            break;
        }
        if n == 0 {
            thread::sleep(Duration::from_micros(200));
        }
    }
    let counts = parts.file.finish()?;
    Ok((path, counts))
}
