//! The `recorder` process: subscribes to every stream of the run with the recorder's deep
//! buffers, writes every sample into one MCAP file ([`rsm_recordings::RecordingWriter`],
//! the resolved configuration inside), and summarises the deadline monitor's records and
//! the current tracking. It never blocks a publisher (the services discard the oldest
//! sample of a full buffer, which shows as a gap in `seq`), and it is the only process
//! that writes MCAP. It stops on SIGINT/SIGTERM, or when every publisher is gone, and then
//! drains its buffers and finishes a complete file.
//!
//! # A recording that fails
//!
//! A file that cannot be created (a read-only target, a missing permission) fails the
//! recorder before it is ready, so the run never starts. A write that fails during the run
//! (a full disk, a file-size limit: `SIGXFSZ` is ignored, so the write fails with `EFBIG`)
//! ends the recording, not the run: the recorder writes nothing more to the file (it holds
//! every chunk completed before the failure and reads as truncated), goes on draining every
//! stream (the real-time processes never wait for it; in lockstep the plant's wait for it
//! goes on as before) and counting the run, and at the end reports its complete summary
//! with [`RecorderSummary::recording_error`], e.g. `recording /x/run.mcap: write failed
//! after 2093056 bytes: No space left on device (os error 28)`. The `recorder` binary then
//! exits with [`RECORDING_FAILED_EXIT_CODE`], which fails the run.

use std::any::Any;
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use rsm_ipc::{
    ControllerState, CycleTiming, IpcNode, LatencyHistogram, LatencySummary, PlantTruth,
    ServiceNames, Stream, SubscriberRole, cycle_flags,
};
use rsm_recordings::writer::CreateError;
use rsm_recordings::{
    RecordedSample, RecordingInfo, RecordingWriter, WriterOptions, WrittenCounts,
};
use serde::{Deserialize, Serialize};

use crate::hil::setup::{
    IpcError, ProcessSetup, Role, SetupError, from_ipc_errors, report_warnings,
};
pub use crate::hil::streams::Sequenced;
use crate::hil::streams::{RunSample, SampleSink, Subscriptions};

/// Interval of flushing the recording to the OS (bounds what a `kill -9` of the recorder
/// loses).
const FLUSH_INTERVAL: Duration = Duration::from_millis(500);
/// Exit code of the `recorder` binary when the run went through but its recording failed
/// ([`RecorderSummary::recording_error`]; the summary is printed all the same).
pub const RECORDING_FAILED_EXIT_CODE: u8 = 4;
/// Bins of the turnaround histogram and their width.
const HISTOGRAM_BINS: usize = 21;
const HISTOGRAM_BIN_NS: u64 = 25_000;

/// The MCAP writer of a file.
pub type FileWriter = RecordingWriter<BufWriter<File>>;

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
    /// Why the recording failed during the run, if it did: the file holds what was written
    /// before; the rest of this summary is complete.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub recording_error: Option<String>,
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
}

from_ipc_errors!(RecorderError);

/// A recording that failed during the run.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("recording {}: {stage} failed after {bytes} bytes: {reason}", path.display())]
pub struct RecordingFailure {
    /// The file.
    pub path: PathBuf,
    /// What failed: `write` (a sample or a flush) or `finish` (the last chunk, the summary).
    pub stage: &'static str,
    /// The file's size when it failed (what it holds).
    pub bytes: u64,
    /// The reason (the OS's message).
    pub reason: String,
}

/// The MCAP file of a run as a [`SampleSink`]: the writer until a write fails, then the
/// failure. A failure never stops the caller; nothing more is written to the file.
pub struct RecordingFile {
    path: PathBuf,
    state: FileState,
}

enum FileState {
    Writing(Box<FileWriter>),
    Failed(RecordingFailure),
}

impl SampleSink for RecordingFile {
    fn on<T: RunSample>(&mut self, sample: &T, log_time_ns: u64) {
        if let FileState::Writing(w) = &mut self.state
            && let Err(e) = w.write(sample, log_time_ns)
        {
            self.fail("write", e.reason());
        }
    }
}

impl RecordingFile {
    /// The recording `writer` of the file `path`.
    pub fn new(path: PathBuf, writer: FileWriter) -> Self {
        Self {
            path,
            state: FileState::Writing(Box::new(writer)),
        }
    }

    /// The failure, once a write has failed.
    pub fn failure(&self) -> Option<&RecordingFailure> {
        match &self.state {
            FileState::Writing(_) => None,
            FileState::Failed(f) => Some(f),
        }
    }

    /// Hands everything written so far to the OS (a failure ends the recording, as one of
    /// a write).
    pub fn flush(&mut self) {
        if let FileState::Writing(w) = &mut self.state
            && let Err(e) = w.flush()
        {
            self.fail("write", e.reason());
        }
    }

    /// Finishes the file: the messages written per stream, or the first failure.
    pub fn finish(self) -> Result<WrittenCounts, RecordingFailure> {
        match self.state {
            FileState::Writing(w) => (*w).finish().map_err(|e| RecordingFailure {
                bytes: file_size(&self.path),
                path: self.path,
                stage: "finish",
                reason: e.reason(),
            }),
            FileState::Failed(f) => Err(f),
        }
    }

    /// Gives the writer up (its unwritten bytes too: the file keeps what it holds) and keeps
    /// the failure. Called while writing only.
    fn fail(&mut self, stage: &'static str, reason: String) {
        let failed = FileState::Failed(RecordingFailure {
            path: self.path.clone(),
            stage,
            bytes: 0,
            reason,
        });
        if let FileState::Writing(w) = std::mem::replace(&mut self.state, failed) {
            let (file, _unwritten) = (*w).abandon().into_parts();
            drop(file);
        }
        // The size once nothing more can reach the file.
        if let FileState::Failed(f) = &mut self.state {
            f.bytes = file_size(&self.path);
        }
    }
}

/// The size of the file `path` (0 if it cannot be read).
fn file_size(path: &Path) -> u64 {
    std::fs::metadata(path).map_or(0, |m| m.len())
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

/// Every sample counts (with its gap in `seq`); the timings, controller states and plant
/// truths feed their figures.
impl SampleSink for RunStats {
    fn on<T: RunSample>(&mut self, sample: &T, _log_time_ns: u64) {
        self.count::<T>(Sequenced::seq(sample));
        let sample: &dyn Any = sample;
        if let Some(t) = sample.downcast_ref::<CycleTiming>() {
            self.timing(t);
        } else if let Some(s) = sample.downcast_ref::<ControllerState>() {
            self.current_reference(s.seq, s.i_ref_dq_a);
        } else if let Some(t) = sample.downcast_ref::<PlantTruth>() {
            self.current(t.seq, t.i_dq_a);
        }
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

/// Removes the entries of `waiting` older than `seq`.
fn drop_older(waiting: &mut BTreeMap<u64, [f64; 2]>, seq: u64) {
    while let Some((&oldest, _)) = waiting.first_key_value()
        && oldest < seq
    {
        waiting.pop_first();
    }
}

/// Runs the recorder of `setup`, writing to `output` (no file if `None`); `on_ready` is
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
    )?;
    let inputs = Subscriptions::new(&node, SubscriberRole::Recorder, &Stream::ALL)?;
    let recording = match output {
        Some(path) => {
            // A file-size limit (RLIMIT_FSIZE) kills a process that exceeds it with SIGXFSZ
            // unless ignored; ignored, the write fails with EFBIG and the recording ends as
            // on a full disk.
            // SAFETY: sets the disposition of one signal to SIG_IGN; no handler runs.
            unsafe { libc::signal(libc::SIGXFSZ, libc::SIG_IGN) };
            Some(RecordingFile::new(
                path.to_path_buf(),
                create_writer(setup, path)?,
            ))
        }
        None => None,
    };
    // Lockstep: the plant waits for the recorder by this progress (lossless lockstep).
    let lockstep_progress = (setup.config.run.mode == rsm_config::RunMode::Lockstep)
        .then(|| rsm_ipc::progress::RecorderProgress::open(node.names()))
        .transpose()?;
    let warnings = setup.apply_realtime(Role::Recorder)?;
    report_warnings(Role::Recorder, &warnings);
    on_ready();

    // The file first, then the statistics, for every sample.
    let mut sinks = (recording, RunStats::new());
    let mut last_flush = Instant::now();
    let mut last_progress = Instant::now();
    inputs.drain_until_done(&node, &mut sinks, |(recording, stats)| {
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
        if last_flush.elapsed() > FLUSH_INTERVAL {
            if let Some(r) = recording.as_mut() {
                r.flush();
            }
            last_flush = Instant::now();
        }
    })?;
    let (recording, stats) = sinks;
    let failure = recording.and_then(|r| r.finish().err());
    let mut summary = stats.finish();
    summary.recording_error = failure.map(|f| f.to_string());
    Ok(summary)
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
