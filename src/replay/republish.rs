//! Republishing a recording's inputs on the iceoryx2 services of a run, standing in for
//! the plant, so that a live `controller` process (another build or configuration) runs
//! against them; what it answers is recorded to a new MCAP file.
//!
//! # One cycle, as the plant does it
//!
//! The republish is a plant side of the one plant-side cycle ([`crate::hil::cycle`]): the
//! recording's measurements, in `seq` order, are its samples (no true state: like a board,
//! a recording has none to give) and the recorded setpoints of the same `seq` are the
//! run's setpoint source (a sample whose setpoint was not recorded goes out without one).
//! Each cycle publishes the setpoint, then the measurement, then notifies the
//! plant-to-controller event (the `event` wait strategy), and waits for the answer as the
//! pacing says. Nothing recorded is applied anywhere: the republish closes no cycle on a
//! machine (no deadline monitor, no safe state), it counts the answers. Pacing:
//!
//! - [`Pacing::Speed`]: measurement k is published at `start + (t_k - t_0) / speed` on
//!   CLOCK_MONOTONIC (absolute sleeps; a late wake-up does not shift later samples), with
//!   `t_k` the recorded sampling instant, stamped with its publication instant (as the plant
//!   stamps its samples in realtime, so the answers' latencies are the live controller's);
//!   its answer counts if it arrives within the period scaled by the speed (the cycle's
//!   external pacing).
//! - [`Pacing::AsFastAsPossible`]: lockstep; measurement k+1 is published once actuation k
//!   has arrived, or after the answer timeout (then counted as unanswered). Samples keep the
//!   recorded stamps.
//!
//! # Recording the answers
//!
//! With a record path, a recorder thread (its own node, subscribers of the recorder role
//! with their deep buffers) writes every measurement, setpoint, actuation and controller
//! state it receives, with the receive instant (CLOCK_MONOTONIC) as log time, and the
//! configuration stored in the replayed recording as `config.toml` (the live controller's
//! own configuration is not known here). It never holds up the publishing loop: the two
//! threads share nothing but a stop flag.

use std::collections::BTreeMap;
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
    Actuation, CycleTiming, IpcNode, Measurement, PlantTruth, RunId, ServiceNames, Setpoint,
    Stream, Subscriber, SubscriberRole, Wake, monotonic_now_ns,
};
use rsm_recordings::writer::CreateError;
use rsm_recordings::{RecordingInfo, RecordingWriter, WriterOptions, WrittenCounts};

use super::input::{LoadedRecording, RecordingInputError};
use crate::hil::cycle::{self, Begin, PlantSide, Sample, SetpointSource, Verdict, run_cycle};
use crate::hil::monitor::Received;
use crate::hil::plant::{PlantLink, PlantProcessError, PlantReport, SafeStateReason};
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
    /// The plant-side cycle failed (publishing, receiving).
    #[error(transparent)]
    Cycle(#[from] PlantProcessError),
}

from_ipc_errors!(RepublishError);

/// What a republish did.
#[derive(Debug, Clone, PartialEq)]
pub struct RepublishSummary {
    /// Run id of the services.
    pub run_id: String,
    /// Measurements published.
    pub published: u64,
    /// Measurements whose actuation (same `seq`) arrived at the publishing loop in time
    /// (paced: within the scaled period; lockstep: within the answer timeout).
    pub answered: u64,
    /// Measurements whose actuation arrived, but after their time (paced: after the scaled
    /// period; a controller that does not keep up at this speed).
    pub late: u64,
    /// Measurements whose actuation did not arrive in time (the late ones included).
    pub unanswered: u64,
    /// Whether SIGINT or SIGTERM stopped the republish before the last measurement.
    pub interrupted: bool,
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
        writeln!(
            f,
            "late:        {} (answered after their period)",
            self.late
        )?;
        write!(f, "duration:    {:.3} s", self.duration_s)?;
        if self.interrupted {
            write!(f, "\ninterrupted: by a stop signal")?;
        }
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
/// Longest wait for a late answer to the last measurement.
const LAST_ANSWER_WAIT_NS: u64 = 200_000_000;
/// The control period assumed for a recording of one measurement (the default rate's).
const DEFAULT_PERIOD_S: f64 = 250e-6;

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
    let setpoints = RecordedSetpoints(
        loaded
            .recording
            .samples::<Setpoint>()
            .map(|s| (s.seq, s))
            .collect(),
    );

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
        &node,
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
    let done = result?;
    Ok(RepublishSummary {
        run_id: options.run_id.as_str().to_owned(),
        published: done.published,
        answered: done.answered,
        late: done.late,
        unanswered: done.published - done.answered,
        interrupted: done.interrupted,
        duration_s: done.duration_s,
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

/// What the publishing loop did.
struct Published {
    published: u64,
    answered: u64,
    late: u64,
    interrupted: bool,
    duration_s: f64,
}

/// The publishing loop: waits for the controller, then runs the plant-side cycle with the
/// recording as its plant side.
fn publish_all(
    measurements: &[Measurement],
    setpoints: &RecordedSetpoints,
    options: &RepublishOptions,
    node: &IpcNode,
    ports: &Ports,
    with_recorder: bool,
    on_progress: &mut dyn FnMut(RepublishProgress),
) -> Result<Published, RepublishError> {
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

    let period_s = recorded_period_s(measurements);
    let (mut pacing, speed) = match options.pacing {
        Pacing::Speed(speed) => (
            cycle::Pacing::External {
                period_ns: (period_s / speed * 1e9).round() as u64,
            },
            Some(speed),
        ),
        Pacing::AsFastAsPossible => (cycle::Pacing::Lockstep, None),
    };
    let total = measurements.len() as u64;
    let mut side = RecordedSide {
        measurements,
        next: 0,
        speed,
        start_ns: None,
        period_s,
        answered: 0,
        on_progress,
    };
    let mut link = RepublishLink {
        node,
        ports,
        timeout_ns,
        late: 0,
        answered_seq: None,
    };
    let report = run_cycle(setpoints, &mut side, &mut link, &mut pacing, u64::MAX)?;
    let published = side.next as u64;
    // The answer to the last measurement, if it is late: waited for a little longer.
    if let Some(last) = measurements.get(side.next.wrapping_sub(1))
        && link.answered_seq != Some(last.seq)
        && !report.interrupted
    {
        let deadline_ns = monotonic_now_ns().saturating_add(timeout_ns.min(LAST_ANSWER_WAIT_NS));
        link.wait_late_answer(last.seq, deadline_ns)?;
    }
    (side.on_progress)(RepublishProgress {
        published,
        answered: side.answered,
        total,
    });
    Ok(Published {
        published,
        answered: side.answered,
        late: link.late,
        interrupted: report.interrupted,
        duration_s: report.loop_s,
    })
}

/// The control period of a recording: the mean spacing of its sampling instants per `seq`
/// (simulated time in lockstep, CLOCK_MONOTONIC in realtime), [`DEFAULT_PERIOD_S`] for
/// fewer than two measurements.
fn recorded_period_s(measurements: &[Measurement]) -> f64 {
    match (measurements.first(), measurements.last()) {
        (Some(first), Some(last))
            if last.seq > first.seq && last.t_sample_ns > first.t_sample_ns =>
        {
            (last.t_sample_ns - first.t_sample_ns) as f64 * 1e-9 / (last.seq - first.seq) as f64
        }
        _ => DEFAULT_PERIOD_S,
    }
}

/// The recorded setpoints by `seq`: the run's setpoint source.
struct RecordedSetpoints(BTreeMap<u64, Setpoint>);

impl SetpointSource for RecordedSetpoints {
    fn setpoint(&self, seq: u64, _period_s: f64) -> Option<Setpoint> {
        self.0.get(&seq).copied()
    }
}

/// The recording as a plant side: its measurements in `seq` order are the samples.
struct RecordedSide<'a> {
    measurements: &'a [Measurement],
    /// Index of the next measurement (= measurements published).
    next: usize,
    /// Paced: the speed factor.
    speed: Option<f64>,
    /// Paced: when the first measurement was published.
    start_ns: Option<u64>,
    period_s: f64,
    answered: u64,
    on_progress: &'a mut dyn FnMut(RepublishProgress),
}

impl PlantSide for RecordedSide<'_> {
    type Error = RepublishError;

    fn period_s(&self) -> f64 {
        self.period_s
    }

    /// The next recorded measurement, paced: at its recorded offset over the speed.
    fn begin<L: PlantLink>(&mut self, _k: u64, _link: &mut L) -> Result<Begin, RepublishError> {
        let Some(measurement) = self.measurements.get(self.next) else {
            return Ok(Begin::End);
        };
        let published = self.next as u64;
        if published.is_multiple_of(REPUBLISH_PROGRESS_SAMPLES) {
            (self.on_progress)(RepublishProgress {
                published,
                answered: self.answered,
                total: self.measurements.len() as u64,
            });
        }
        if let Some(speed) = self.speed {
            let start_ns = *self.start_ns.get_or_insert_with(monotonic_now_ns);
            let t0_ns = self.measurements.first().map_or(0, |m| m.t_sample_ns);
            let offset_ns = measurement.t_sample_ns.saturating_sub(t0_ns) as f64 / speed;
            sleep_until_ns(start_ns.saturating_add(offset_ns as u64));
        }
        self.next += 1;
        Ok(Begin::Sample(Sample {
            seq: measurement.seq,
            measurement: *measurement,
            truth: None,
            arrived_ns: None,
        }))
    }

    /// Nothing is applied: the cycle's record is its seq only, and the republish goes on.
    fn close(&mut self, seq: u64, _controller_gone: bool) -> (CycleTiming, Verdict) {
        (
            CycleTiming {
                seq,
                ..CycleTiming::default()
            },
            Verdict::Go,
        )
    }

    fn answer_reserve_ns(&self) -> u64 {
        0
    }

    /// A recording has no period to run.
    fn advance(&mut self, _setpoint: Option<&Setpoint>) {}

    fn commit<L: PlantLink>(
        &mut self,
        _seq: u64,
        _t_sample_ns: u64,
        _setpoint: Option<&Setpoint>,
        received: Option<Received>,
        _link: &mut L,
    ) -> Result<(), RepublishError> {
        self.answered += u64::from(received.is_some());
        Ok(())
    }

    /// Never reached: the republish's verdict is always to go on, and its link sees no
    /// foreign publisher.
    fn enter_safe_state<L: PlantLink>(
        &mut self,
        seq: u64,
        reason: SafeStateReason,
        _link: &mut L,
        _pacing: &mut cycle::Pacing,
    ) -> RepublishError {
        RepublishError::Cycle(PlantProcessError::Link(format!(
            "republish stopped after measurement {seq}: {reason}"
        )))
    }

    fn finish(&mut self, _report: &mut PlantReport, _pacing: &cycle::Pacing) {}
}

/// The republish's link: the plant side's sample ports and the answers' deep buffer.
struct RepublishLink<'a> {
    node: &'a IpcNode,
    ports: &'a Ports,
    /// Lockstep: how long an answer is waited for.
    timeout_ns: u64,
    /// Answers that came after their time.
    late: u64,
    /// The last answer that came in time.
    answered_seq: Option<u64>,
}

impl RepublishLink<'_> {
    /// Drains the answers, counting the late ones, until the one of `seq` is there or
    /// `deadline_ns` has passed.
    fn wait_late_answer(&mut self, seq: u64, deadline_ns: u64) -> Result<(), PlantProcessError> {
        loop {
            while let Some(actuation) = self.ports.actuations.receive()? {
                self.late += 1;
                if actuation.seq == seq {
                    return Ok(());
                }
            }
            if monotonic_now_ns() >= deadline_ns || self.node.termination_requested() {
                return Ok(());
            }
            thread::sleep(POLL);
        }
    }
}

impl PlantLink for RepublishLink<'_> {
    /// Connected before the cycle starts ([`publish_all`]).
    fn connect(&mut self) -> Result<(), PlantProcessError> {
        Ok(())
    }

    fn publish_sample(
        &mut self,
        setpoint: Option<&Setpoint>,
        truth: Option<&PlantTruth>,
        measurement: &Measurement,
    ) -> Result<(), PlantProcessError> {
        Ok(self.ports.samples.publish(setpoint, truth, measurement)?)
    }

    /// The republish records no deadline monitor's cycles.
    fn publish_timing(&mut self, _timing: &CycleTiming) -> Result<(), PlantProcessError> {
        Ok(())
    }

    fn publish_truth(&mut self, _truth: &PlantTruth) -> Result<(), PlantProcessError> {
        Ok(())
    }

    /// Drains the answers until the one of `seq` is there (older ones, late answers, are
    /// counted and dropped) or `deadline_ns` has passed.
    fn wait_actuation(
        &mut self,
        seq: u64,
        deadline_ns: u64,
    ) -> Result<Option<Received>, PlantProcessError> {
        loop {
            while let Some(actuation) = self.ports.actuations.receive()? {
                if actuation.seq < seq {
                    self.late += 1;
                }
                if actuation.seq == seq {
                    self.answered_seq = Some(seq);
                    return Ok(Some(Received {
                        actuation,
                        t_act_rx_ns: monotonic_now_ns(),
                    }));
                }
            }
            if monotonic_now_ns() >= deadline_ns || self.node.termination_requested() {
                return Ok(None);
            }
            thread::sleep(POLL);
        }
    }

    fn termination_requested(&self) -> bool {
        self.node.termination_requested()
    }

    /// The controller is gone once nothing publishes actuations any more.
    fn peer_gone(&self) -> bool {
        self.ports.actuations.publisher_count() == 0
    }

    fn lockstep_answer_timeout_ns(&self) -> u64 {
        self.timeout_ns
    }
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
