//! The `recorder` process: subscribes to every stream of the run with the recorder's deep
//! buffers, writes every sample into one MCAP file ([`rsm_recordings::RecordingWriter`],
//! the resolved configuration inside), and summarises the deadline monitor's records and
//! the current tracking. It never blocks a publisher (the services discard the oldest
//! sample of a full buffer, which shows as a gap in `seq`), and it is the only process
//! that writes MCAP. It stops on SIGINT/SIGTERM, or when every publisher is gone, and then
//! drains its buffers and finishes a complete file.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use rsm_ipc::{
    Actuation, ControllerState, CycleTiming, IpcNode, LatencyHistogram, LatencySummary,
    Measurement, PlantTruth, ServiceNames, Setpoint, Stream, Subscriber, SubscriberRole,
    cycle_flags, monotonic_now_ns,
};
use rsm_recordings::writer::{CreateError, FinishError, WriteError};
use rsm_recordings::{RecordedSample, RecordingInfo, RecordingWriter, WriterOptions};
use serde::{Deserialize, Serialize};

use crate::hil::setup::{IpcError, ProcessSetup, Role, SetupError, report_warnings};

/// Pause of the recorder when every buffer is empty.
const IDLE_PAUSE: Duration = Duration::from_micros(500);
/// Interval of flushing the recording to the OS (bounds what a `kill -9` of the recorder
/// loses).
const FLUSH_INTERVAL: Duration = Duration::from_millis(500);
/// Idle time after which the recorder checks whether every publisher is gone.
const IDLE_CHECK: Duration = Duration::from_millis(100);
/// Bins of the turnaround histogram and their width.
const HISTOGRAM_BINS: usize = 21;
const HISTOGRAM_BIN_NS: u64 = 25_000;

type FileWriter = RecordingWriter<BufWriter<File>>;

/// Percentiles of a duration in us.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct PercentilesUs {
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// 99.9th percentile.
    pub p999: f64,
    /// Maximum.
    pub max: f64,
}

impl From<LatencySummary> for PercentilesUs {
    fn from(s: LatencySummary) -> Self {
        let us = |ns: u64| ns as f64 / 1e3;
        Self {
            p50: us(s.p50_ns),
            p99: us(s.p99_ns),
            p999: us(s.p999_ns),
            max: us(s.max_ns),
        }
    }
}

/// The recorder's summary of a run (one JSON line on stdout).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct RecorderSummary {
    /// Cycles closed by the deadline monitor (`CycleTiming` records).
    pub cycles: u64,
    /// Cycles flagged `DEADLINE_MISSED`.
    pub deadline_misses: u64,
    /// Cycles whose next period ran on the fallback voltage (`HELD`).
    pub fallback_periods: u64,
    /// Whether the plant went to the safe state.
    pub safe_state: bool,
    /// Sequence number of the first cycle flagged `SAFE_STATE`.
    pub safe_state_seq: Option<u64>,
    /// Turnaround `t_act_rx - t_sample` of the cycles with an actuation.
    pub turnaround_us: PercentilesUs,
    /// Transport plant -> controller.
    pub transport_in_us: PercentilesUs,
    /// The controller's EKF stage.
    pub ekf_us: PercentilesUs,
    /// The controller's feedback stage.
    pub feedback_us: PercentilesUs,
    /// Transport controller -> plant.
    pub transport_out_us: PercentilesUs,
    /// Turnaround histogram: cycles per 25 us bin (`[0, 25)`, `[25, 50)`, ...; the last bin
    /// collects everything from 500 us up).
    pub turnaround_histogram_25us: Vec<u64>,
    /// RMS of `|i_ref - i|` in A: the controller's current reference of sample k against the
    /// plant's true current at the same instant.
    pub rms_current_error_a: f64,
    /// Samples received per stream.
    pub samples: HashMap<String, u64>,
    /// Sequence numbers missing in the streams the plant publishes every cycle (samples
    /// the recorder lost).
    pub lost_samples: u64,
    /// Measurements without an actuation: sequence numbers missing in the actuations
    /// (the controller skipped a measurement because a newer one had arrived) and those
    /// after the last actuation (the run's last answer came too late).
    pub unanswered_measurements: u64,
    /// Periods whose MEAS frame the wire lost or delivered too late (a bridge run: the
    /// last `CycleTiming`'s `frames_lost + frames_reordered`). They are missing from every
    /// stream the plant side publishes and from the actuations, and are not counted in
    /// `lost_samples` or `unanswered_measurements`.
    #[serde(default)]
    pub wire_skipped_periods: u64,
    /// Wire board -> bridge (estimated; zero without a bridge).
    #[serde(default)]
    pub wire_in_us: PercentilesUs,
    /// Wire bridge -> board (estimated; zero without a bridge).
    #[serde(default)]
    pub wire_out_us: PercentilesUs,
}

/// Prefix of the recorder's progress lines on stdout (`progress {json}`, a [`RunProgress`]),
/// printed with `--progress-interval-ms` for the launcher's status line.
pub const PROGRESS_PREFIX: &str = "progress ";

/// The run so far, as the recorder sees it: what the terminal status line of `rsm-hil run`
/// shows.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct RunProgress {
    /// Cycles closed by the deadline monitor so far.
    pub cycles: u64,
    /// Cycles flagged `DEADLINE_MISSED` so far.
    pub deadline_misses: u64,
    /// 99th percentile of the turnaround so far, in us (0 before the first answer).
    pub turnaround_p99_us: f64,
}

/// Failure of the recorder process.
#[derive(Debug, thiserror::Error)]
pub enum RecorderError {
    /// The process could not be set up.
    #[error(transparent)]
    Setup(#[from] SetupError),
    /// An iceoryx2 operation failed.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// The recording could not be created.
    #[error(transparent)]
    Create(#[from] CreateError),
    /// The recording's directory could not be created.
    #[error("cannot create the recording directory {}: {source}", path.display())]
    Directory {
        /// The directory.
        path: PathBuf,
        /// The reason.
        #[source]
        source: std::io::Error,
    },
    /// Writing the recording failed.
    #[error(transparent)]
    Write(#[from] WriteError),
    /// Finishing the recording failed.
    #[error(transparent)]
    Finish(#[from] FinishError),
}

/// The run's statistics, accumulated sample by sample: what the recorder reports at the
/// end of a run, and what `rsm-hil report` computes again from a recording
/// ([`crate::report`]), with one implementation.
pub struct RunStats {
    summary: RecorderSummary,
    turnaround: LatencyHistogram,
    transport_in: LatencyHistogram,
    ekf: LatencyHistogram,
    feedback: LatencyHistogram,
    transport_out: LatencyHistogram,
    wire_in: LatencyHistogram,
    wire_out: LatencyHistogram,
    /// Sequence gaps per stream.
    gaps: HashMap<Stream, u64>,
    last_timing: Option<CycleTiming>,
    i_ref_by_seq: BTreeMap<u64, [f64; 2]>,
    i_true_by_seq: BTreeMap<u64, [f64; 2]>,
    error_sq_sum: f64,
    error_count: u64,
    last_seq: HashMap<&'static str, u64>,
}

impl Default for RunStats {
    fn default() -> Self {
        Self::new()
    }
}

impl RunStats {
    /// No samples yet.
    pub fn new() -> Self {
        Self {
            summary: RecorderSummary {
                turnaround_histogram_25us: vec![0; HISTOGRAM_BINS],
                ..RecorderSummary::default()
            },
            turnaround: LatencyHistogram::new(),
            transport_in: LatencyHistogram::new(),
            ekf: LatencyHistogram::new(),
            feedback: LatencyHistogram::new(),
            transport_out: LatencyHistogram::new(),
            wire_in: LatencyHistogram::new(),
            wire_out: LatencyHistogram::new(),
            gaps: HashMap::new(),
            last_timing: None,
            i_ref_by_seq: BTreeMap::new(),
            i_true_by_seq: BTreeMap::new(),
            error_sq_sum: 0.0,
            error_count: 0,
            last_seq: HashMap::new(),
        }
    }

    /// Counts a sample and the gap in `seq` before it: a gap in a stream the plant
    /// publishes every cycle is a sample the recorder lost; a gap in the actuations is a
    /// measurement the controller never answered (it takes the newest one).
    pub fn count<T: RecordedSample>(&mut self, seq: u64) {
        let name = T::STREAM.name();
        *self.summary.samples.entry(name.to_owned()).or_insert(0) += 1;
        if let Some(last) = self.last_seq.insert(name, seq)
            && seq > last + 1
        {
            *self.gaps.entry(T::STREAM).or_insert(0) += seq - last - 1;
        }
    }

    /// Counts a cycle closed by the deadline monitor: misses, fallback periods, the safe
    /// state, and the turnaround with its breakdown of the cycles with an actuation.
    pub fn timing(&mut self, t: &CycleTiming) {
        let s = &mut self.summary;
        s.cycles += 1;
        if t.flags & cycle_flags::DEADLINE_MISSED != 0 {
            s.deadline_misses += 1;
        }
        if t.flags & cycle_flags::HELD != 0 {
            s.fallback_periods += 1;
        }
        if t.flags & cycle_flags::SAFE_STATE != 0 && !s.safe_state {
            s.safe_state = true;
            s.safe_state_seq = Some(t.seq);
        }
        self.last_timing = Some(*t);
        if t.wire_in_ns != 0 || t.wire_out_ns != 0 {
            self.wire_in.record(t.wire_in_ns);
            self.wire_out.record(t.wire_out_ns);
        }
        if t.t_act_rx_ns != 0 {
            self.turnaround.record(t.turnaround_ns);
            self.transport_in.record(t.transport_in_ns);
            self.ekf.record(t.ekf_ns);
            self.feedback.record(t.feedback_ns);
            self.transport_out.record(t.transport_out_ns);
            let bin = usize::try_from(t.turnaround_ns / HISTOGRAM_BIN_NS)
                .unwrap_or(usize::MAX)
                .min(HISTOGRAM_BINS - 1);
            if let Some(n) = s.turnaround_histogram_25us.get_mut(bin) {
                *n += 1;
            }
        }
    }

    /// The controller's current reference of sample `seq` (paired with the current of
    /// [`RunStats::current`], whichever comes first). Each stream comes in `seq` order, so
    /// a current older than `seq` still waiting has no reference (an unanswered
    /// measurement) and never will: it is dropped, which bounds the waiting maps over a run
    /// of any length.
    pub fn current_reference(&mut self, seq: u64, i_ref_dq_a: [f64; 2]) {
        match self.i_true_by_seq.remove(&seq) {
            Some(i) => self.accumulate_error(i_ref_dq_a, i),
            None => {
                self.i_ref_by_seq.insert(seq, i_ref_dq_a);
            }
        }
        drop_older(&mut self.i_true_by_seq, seq);
    }

    /// The current of sample `seq` the reference is compared with (the plant's true
    /// current; a report of a recording without it uses the measured one).
    pub fn current(&mut self, seq: u64, i_dq_a: [f64; 2]) {
        match self.i_ref_by_seq.remove(&seq) {
            Some(r) => self.accumulate_error(r, i_dq_a),
            None => {
                self.i_true_by_seq.insert(seq, i_dq_a);
            }
        }
        drop_older(&mut self.i_ref_by_seq, seq);
    }

    /// Samples waiting for their partner (a test's view of the bound).
    pub fn unpaired(&self) -> usize {
        self.i_ref_by_seq.len() + self.i_true_by_seq.len()
    }

    fn accumulate_error(&mut self, r: [f64; 2], i: [f64; 2]) {
        let e = (r[0] - i[0]).hypot(r[1] - i[1]);
        self.error_sq_sum += e * e;
        self.error_count += 1;
    }

    /// The run so far (cycles, misses, turnaround p99).
    pub fn progress(&self) -> RunProgress {
        RunProgress {
            cycles: self.summary.cycles,
            deadline_misses: self.summary.deadline_misses,
            turnaround_p99_us: self.turnaround.percentile_ns(0.99) as f64 / 1e3,
        }
    }

    /// Samples with both a current reference and a current (the RMS error's count).
    pub fn current_error_count(&self) -> u64 {
        self.error_count
    }

    /// Cycles with an actuation (the turnaround percentiles' count).
    pub fn answered_cycles(&self) -> u64 {
        self.turnaround.count()
    }

    /// The summary (percentiles, RMS current error; 0 where nothing was counted).
    pub fn finish(mut self) -> RecorderSummary {
        let s = &mut self.summary;
        s.turnaround_us = self.turnaround.summary().into();
        s.transport_in_us = self.transport_in.summary().into();
        s.ekf_us = self.ekf.summary().into();
        s.feedback_us = self.feedback.summary().into();
        s.transport_out_us = self.transport_out.summary().into();
        s.wire_in_us = self.wire_in.summary().into();
        s.wire_out_us = self.wire_out.summary().into();
        // Periods the wire skipped are missing from every plant-side stream and from the
        // actuations; what is missing beyond them the recorder lost (or, in the
        // actuations, the controller never answered).
        let skipped = self
            .last_timing
            .map_or(0, |t| t.frames_lost + t.frames_reordered);
        s.wire_skipped_periods = skipped;
        for (stream, gaps) in &self.gaps {
            let beyond_wire = gaps.saturating_sub(skipped);
            match stream {
                Stream::Actuation => s.unanswered_measurements += beyond_wire,
                Stream::ControllerState => {}
                _ => s.lost_samples += beyond_wire,
            }
        }
        // Measurements after the last actuation went unanswered too (a gap counts only
        // those before it): the run's last measurement when its answer came too late.
        let last_of = |stream: Stream| self.last_seq.get(stream.name()).copied();
        if let Some(measured) = last_of(Stream::Measurement) {
            s.unanswered_measurements += match last_of(Stream::Actuation) {
                Some(answered) => measured.saturating_sub(answered),
                None => measured + 1,
            };
        }
        s.rms_current_error_a = if self.error_count == 0 {
            0.0
        } else {
            (self.error_sq_sum / self.error_count as f64).sqrt()
        };
        self.summary
    }
}

/// The recorder's subscriptions.
struct Inputs {
    measurements: Subscriber<Measurement>,
    setpoints: Subscriber<Setpoint>,
    actuations: Subscriber<Actuation>,
    states: Subscriber<ControllerState>,
    truths: Subscriber<PlantTruth>,
    timings: Subscriber<CycleTiming>,
}

impl Inputs {
    fn publishers(&self) -> usize {
        self.measurements.publisher_count()
            + self.setpoints.publisher_count()
            + self.actuations.publisher_count()
            + self.states.publisher_count()
            + self.truths.publisher_count()
            + self.timings.publisher_count()
    }
}

/// Runs the recorder of `setup`, writing to `output` (no file if `None`); `on_ready` is
/// Removes the entries of `waiting` older than `seq`.
fn drop_older(waiting: &mut BTreeMap<u64, [f64; 2]>, seq: u64) {
    while let Some((&oldest, _)) = waiting.first_key_value()
        && oldest < seq
    {
        waiting.pop_first();
    }
}

/// called once every subscription exists.
pub fn run_recorder(
    setup: &ProcessSetup,
    output: Option<&Path>,
    on_ready: impl FnOnce(),
) -> Result<RecorderSummary, RecorderError> {
    run_recorder_with_progress(setup, output, None, on_ready, |_| {})
}

/// [`run_recorder`] that also calls `on_progress` with the run so far every
/// `progress_interval` (never with `None`), from the recorder's own loop.
pub fn run_recorder_with_progress(
    setup: &ProcessSetup,
    output: Option<&Path>,
    progress_interval: Option<Duration>,
    on_ready: impl FnOnce(),
    mut on_progress: impl FnMut(&RunProgress),
) -> Result<RecorderSummary, RecorderError> {
    let node = IpcNode::new(
        Role::Recorder.name(),
        ServiceNames::new(setup.run_id.clone()),
    )
    .map_err(IpcError::from)?;
    let role = SubscriberRole::Recorder;
    let inputs = Inputs {
        measurements: node.subscriber(role).map_err(IpcError::from)?,
        setpoints: node.subscriber(role).map_err(IpcError::from)?,
        actuations: node.subscriber(role).map_err(IpcError::from)?,
        states: node.subscriber(role).map_err(IpcError::from)?,
        truths: node.subscriber(role).map_err(IpcError::from)?,
        timings: node.subscriber(role).map_err(IpcError::from)?,
    };
    let mut writer = match output {
        Some(path) => Some(create_writer(setup, path)?),
        None => None,
    };
    // Lockstep: the plant waits for the recorder by this progress (lossless lockstep).
    let lockstep_progress = (setup.config.run.mode == rsm_config::RunMode::Lockstep)
        .then(|| rsm_ipc::progress::RecorderProgress::open(node.names()))
        .transpose()
        .map_err(IpcError::from)?;
    let warnings = setup.apply_realtime(Role::Recorder)?;
    report_warnings(Role::Recorder, &warnings);
    on_ready();

    let mut stats = RunStats::new();
    let mut seen_any = false;
    let mut last_flush = Instant::now();
    let mut last_progress = Instant::now();
    let mut idle_since = Instant::now();
    loop {
        let n = drain_all(&inputs, &mut writer, &mut stats)?;
        if let Some(progress) = &lockstep_progress {
            // Every stream is drained up to the cycles closed so far (the timings are
            // drained last in a pass).
            progress.publish(stats.progress().cycles);
        }
        if let Some(interval) = progress_interval
            && last_progress.elapsed() >= interval
        {
            on_progress(&stats.progress());
            last_progress = Instant::now();
        }
        if n > 0 {
            seen_any = true;
            idle_since = Instant::now();
        }
        if last_flush.elapsed() > FLUSH_INTERVAL {
            if let Some(w) = writer.as_mut() {
                w.flush()?;
            }
            last_flush = Instant::now();
        }
        if node.termination_requested() {
            break;
        }
        if n == 0 {
            if seen_any && idle_since.elapsed() > IDLE_CHECK {
                if inputs.publishers() > 0 {
                    node.cleanup_dead_nodes();
                }
                if inputs.publishers() == 0 {
                    break;
                }
                idle_since = Instant::now();
            }
            std::thread::sleep(IDLE_PAUSE);
        }
    }
    // Everything published before the stop is in the buffers: drain them.
    while drain_all(&inputs, &mut writer, &mut stats)? > 0 {}
    if let Some(w) = writer {
        w.finish()?;
    }
    Ok(stats.finish())
}

fn create_writer(setup: &ProcessSetup, path: &Path) -> Result<FileWriter, RecorderError> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|source| RecorderError::Directory {
            path: dir.to_path_buf(),
            source,
        })?;
    }
    let config_toml = setup
        .config
        .to_toml_string()
        .unwrap_or_else(|e| format!("# the configuration could not be serialised: {e}\n"));
    let info = RecordingInfo {
        run_id: setup.run_id.to_string(),
        config_toml,
    };
    Ok(RecordingWriter::create(
        path,
        &info,
        &WriterOptions::default(),
    )?)
}

/// Takes every waiting sample of every stream; returns how many.
fn drain_all(
    inputs: &Inputs,
    writer: &mut Option<FileWriter>,
    stats: &mut RunStats,
) -> Result<usize, RecorderError> {
    let mut n = 0;
    n += drain(&inputs.setpoints, writer, stats, |_, _| {})?;
    n += drain(&inputs.measurements, writer, stats, |_, _| {})?;
    n += drain(&inputs.actuations, writer, stats, |_, _| {})?;
    n += drain(&inputs.states, writer, stats, |st, s: &ControllerState| {
        st.current_reference(s.seq, s.i_ref_dq_a);
    })?;
    n += drain(&inputs.truths, writer, stats, |st, t: &PlantTruth| {
        st.current(t.seq, t.i_dq_a);
    })?;
    n += drain(&inputs.timings, writer, stats, |st, t: &CycleTiming| {
        st.timing(t)
    })?;
    Ok(n)
}

fn drain<T: RecordedSample + Sequenced>(
    subscriber: &Subscriber<T>,
    writer: &mut Option<FileWriter>,
    stats: &mut RunStats,
    mut on_sample: impl FnMut(&mut RunStats, &T),
) -> Result<usize, RecorderError> {
    let mut n = 0;
    while let Some(sample) = subscriber.receive().map_err(IpcError::from)? {
        let log_time_ns = monotonic_now_ns();
        if let Some(w) = writer.as_mut() {
            w.write(&sample, log_time_ns)?;
        }
        stats.count::<T>(sample.seq());
        on_sample(stats, &sample);
        n += 1;
    }
    Ok(n)
}

/// The sequence number of a sample (shared with the live view, which decimates by it).
pub trait Sequenced {
    /// The sample's `seq`.
    fn seq(&self) -> u64;
}

macro_rules! sequenced {
    ($($ty:ty),*) => {
        $(impl Sequenced for $ty {
            fn seq(&self) -> u64 {
                self.seq
            }
        })*
    };
}
sequenced!(
    Measurement,
    Setpoint,
    Actuation,
    ControllerState,
    PlantTruth,
    CycleTiming
);

#[cfg(test)]
mod tests {
    use super::*;

    /// Over a long run where every third measurement goes unanswered (its current never
    /// gets a reference), the currents waiting for a partner stay bounded, and every
    /// answered sample is paired exactly once.
    #[test]
    fn unanswered_measurements_do_not_accumulate() {
        let mut stats = RunStats::new();
        let mut answered = 0;
        for seq in 0..300_000u64 {
            stats.current(seq, [1.0, 2.0]);
            if seq % 3 != 0 {
                stats.current_reference(seq, [1.0, 2.5]);
                answered += 1;
            }
            assert!(
                stats.unpaired() <= 2,
                "seq {seq}: {} waiting",
                stats.unpaired()
            );
        }
        assert_eq!(stats.current_error_count(), answered);
    }

    /// A report feeds the references before the currents of the same seq: pairs still form.
    #[test]
    fn references_first_still_pair() {
        let mut stats = RunStats::new();
        for seq in 0..1000u64 {
            stats.current_reference(seq, [0.0, 1.0]);
            stats.current(seq, [0.0, 0.0]);
        }
        assert_eq!(stats.current_error_count(), 1000);
        assert_eq!(stats.unpaired(), 0);
    }
}

#[cfg(test)]
mod unanswered_tests {
    use super::*;
    use rsm_ipc::{Actuation, Measurement};

    /// Unanswered measurements are those without an actuation, inside the run (a gap in
    /// the actuations' seq) and at its end (after the last actuation).
    #[test]
    fn trailing_unanswered_measurements_are_counted() {
        let mut stats = RunStats::new();
        for seq in 0..10 {
            stats.count::<Measurement>(seq);
            if seq != 4 && seq < 8 {
                stats.count::<Actuation>(seq);
            }
        }
        assert_eq!(stats.finish().unanswered_measurements, 3);
    }
}
