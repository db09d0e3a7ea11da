//! `rsm-hil sweep run`: trials of a trial list, one or all on local worker threads, each
//! a result line.
//!
//! A trial runs exactly as `rsm-hil simulate --config CONFIG --set K=V ... --json` does
//! (the same loading, the same simulation, the same [`RunMetrics`] serialisation): its
//! `metrics` are the fields `simulate --json` prints. A trial that cannot run (an override
//! the checker rejects, a missing file, a panic in the solver) is a result with `ok =
//! false` and its `error`, never the end of the campaign.
//!
//! Resume: trials whose id is already in the results file are skipped; a torn last line (an
//! interrupted write) and lines that are no result are dropped when the file is rewritten.
//! At the end of a run over all trials the file holds one line per trial, sorted by index.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::io::{IsTerminal as _, Write as _};
use std::panic::AssertUnwindSafe;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::Context as _;
use rsm_config::Config;
use rsm_machine::fem::MachineData;
use serde::{Deserialize, Serialize};
use serde_json::Value;

use super::plan::{Trial, overrides_of};
use crate::simulation::{MetricsSettings, RunMetrics, simulate};

/// Stack of a worker thread (the NMPC's matrices live on the stack).
const WORKER_STACK_BYTES: usize = 64 << 20;

/// One result line.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrialResult {
    /// The trial's id.
    pub id: String,
    /// The trial's index.
    pub index: u64,
    /// The trial's seed.
    pub seed: u64,
    /// The trial's overrides.
    pub overrides: serde_json::Map<String, Value>,
    /// Whether the trial ran to its end.
    pub ok: bool,
    /// Why not, when it did not.
    pub error: Option<String>,
    /// The `simulate --json` summary, when it ran.
    pub metrics: Option<Value>,
    /// Wall time of the trial in s (loading included).
    pub wall_s: f64,
    /// The trial's base configuration.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub config: Option<String>,
}

/// A trial list that cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum TrialFileError {
    /// The file could not be read.
    #[error("{}: cannot read file: {reason}", path.display())]
    Read {
        /// The trial file.
        path: PathBuf,
        /// The operating system's reason.
        reason: std::io::Error,
    },
    /// A line is no trial, or ids or indexes repeat.
    #[error("{}: line {line}: {message}", path.display())]
    Invalid {
        /// The trial file.
        path: PathBuf,
        /// Line number from 1.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// `--index` names no trial of the list.
    #[error("{}: no trial has index {index}", path.display())]
    NoSuchIndex {
        /// The trial file.
        path: PathBuf,
        /// The index asked for.
        index: u64,
    },
}

/// Reads a trial list (JSON lines; empty lines are skipped).
pub fn read_trials(path: &Path) -> Result<Vec<Trial>, TrialFileError> {
    let text = std::fs::read_to_string(path).map_err(|reason| TrialFileError::Read {
        path: path.to_path_buf(),
        reason,
    })?;
    let mut trials: Vec<Trial> = Vec::new();
    let mut ids = HashSet::new();
    let mut indexes = HashSet::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let invalid = |message: String| TrialFileError::Invalid {
            path: path.to_path_buf(),
            line: i + 1,
            message,
        };
        let trial: Trial = serde_json::from_str(line).map_err(|e| invalid(e.to_string()))?;
        if !ids.insert(trial.id.clone()) {
            return Err(invalid(format!("id `{}` is repeated", trial.id)));
        }
        if !indexes.insert(trial.index) {
            return Err(invalid(format!("index {} is repeated", trial.index)));
        }
        trials.push(trial);
    }
    Ok(trials)
}

/// Runs one trial. `trial_dir` is the trial file's directory (a relative `config` is
/// relative to it); `config` replaces the trial's base configuration when given.
pub fn run_trial(
    trial: &Trial,
    trial_dir: &Path,
    config: Option<&Path>,
    machines: &mut MachineCache,
) -> TrialResult {
    let start = Instant::now();
    let outcome = std::panic::catch_unwind(AssertUnwindSafe(|| {
        trial_metrics(trial, trial_dir, config, machines)
    }));
    let (metrics, error) = match outcome {
        Ok(Ok(metrics)) => (Some(metrics), None),
        Ok(Err(err)) => (None, Some(format!("{err:#}"))),
        Err(panic) => {
            let what = panic
                .downcast_ref::<&str>()
                .map(|s| (*s).to_owned())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "(no message)".to_owned());
            (None, Some(format!("panicked: {what}")))
        }
    };
    TrialResult {
        id: trial.id.clone(),
        index: trial.index,
        seed: trial.seed,
        overrides: trial.overrides.clone(),
        ok: metrics.is_some(),
        error,
        metrics,
        wall_s: start.elapsed().as_secs_f64(),
        config: trial.config.clone(),
    }
}

/// Machine data files loaded by one worker, by path.
#[derive(Default)]
pub struct MachineCache(HashMap<PathBuf, MachineData>);

/// The base configuration of `trial`.
pub fn trial_config_path(
    trial: &Trial,
    trial_dir: &Path,
    config: Option<&Path>,
) -> anyhow::Result<PathBuf> {
    match (config, &trial.config) {
        (Some(path), _) => Ok(path.to_path_buf()),
        (None, Some(path)) => Ok(trial_dir.join(path)),
        (None, None) => anyhow::bail!("the trial names no base configuration (`config`)"),
    }
}

/// The `simulate --json` summary of `trial`, as `rsm-hil simulate` computes it.
fn trial_metrics(
    trial: &Trial,
    trial_dir: &Path,
    config: Option<&Path>,
    machines: &mut MachineCache,
) -> anyhow::Result<Value> {
    let path = trial_config_path(trial, trial_dir, config)?;
    let overrides = overrides_of(&trial.overrides)?;
    let config = Config::load_with_overrides(&path, &overrides)?;
    let data_file = config.machine.data_file.clone();
    let machine = match machines.0.entry(data_file) {
        std::collections::hash_map::Entry::Occupied(e) => e.into_mut(),
        std::collections::hash_map::Entry::Vacant(e) => {
            let machine = crate::loader::machine_data(&config)?;
            e.insert(machine)
        }
    };
    let scenario = config.load_scenario()?;
    let run = simulate(&config, machine, scenario)?;
    let metrics: RunMetrics = run.metrics(&MetricsSettings::default());
    Ok(serde_json::to_value(&metrics)?)
}

/// A result line's JSON (one line, no newline).
pub fn result_line(result: &TrialResult) -> anyhow::Result<String> {
    serde_json::to_string(result).context("cannot serialise a result")
}

/// Result lines by id: (index, the line as written).
type Lines = BTreeMap<String, (u64, String)>;

/// The results already in `path` (missing file: none) and whether the file needs a rewrite
/// (a torn or foreign line).
fn read_results(path: &Path) -> anyhow::Result<(Lines, bool)> {
    let text = match std::fs::read_to_string(path) {
        Ok(text) => text,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok((BTreeMap::new(), false)),
        Err(e) => return Err(e).with_context(|| format!("{}: cannot read file", path.display())),
    };
    let mut results = BTreeMap::new();
    let mut dirty = false;
    let complete = text.ends_with('\n');
    let lines: Vec<&str> = text.split('\n').collect();
    let last = lines.len().saturating_sub(1);
    for (i, line) in lines.iter().enumerate() {
        if i == last && complete {
            break; // The empty string after the final newline.
        }
        if line.trim().is_empty() {
            continue;
        }
        if i == last {
            // No newline after it: the write was interrupted.
            eprintln!(
                "sweep run: {}: ignoring the torn last line ({} bytes)",
                path.display(),
                line.len()
            );
            dirty = true;
            continue;
        }
        match serde_json::from_str::<TrialResult>(line) {
            Ok(result) => {
                results.insert(result.id.clone(), (result.index, (*line).to_owned()));
            }
            Err(e) => {
                eprintln!(
                    "sweep run: {}: line {}: ignoring a line that is no result ({e})",
                    path.display(),
                    i + 1
                );
                dirty = true;
            }
        }
    }
    Ok((results, dirty))
}

/// Writes `lines` (sorted by index, then id) to `path` through a temporary file.
fn rewrite(path: &Path, results: &Lines) -> anyhow::Result<()> {
    let mut sorted: Vec<(&u64, &String, &String)> = results
        .iter()
        .map(|(id, (index, line))| (index, id, line))
        .collect();
    sorted.sort();
    let mut text = String::new();
    for (_, _, line) in sorted {
        text.push_str(line);
        text.push('\n');
    }
    let file_name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "results".to_owned());
    let tmp = path.with_file_name(format!(".{file_name}.tmp-{}", std::process::id()));
    std::fs::write(&tmp, text).with_context(|| format!("{}: cannot write file", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("{}: cannot replace file", path.display()))
}

/// Whether the file `path` exists and its last byte is no newline (a torn line).
fn ends_torn(path: &Path) -> bool {
    use std::io::{Read as _, Seek as _, SeekFrom};
    let Ok(mut file) = std::fs::File::open(path) else {
        return false;
    };
    let mut last = [0u8; 1];
    file.seek(SeekFrom::End(-1)).is_ok() && file.read_exact(&mut last).is_ok() && last[0] != b'\n'
}

/// Appends `line` and a newline to `path` in one write (a newline first when `check_torn`
/// and the file ends in a torn line, so that this line stays whole).
fn append(path: &Path, line: &str, check_torn: bool) -> anyhow::Result<()> {
    let torn = check_torn && ends_torn(path);
    let mut text = String::with_capacity(line.len() + 2);
    if torn {
        text.push('\n');
    }
    text.push_str(line);
    text.push('\n');
    let mut file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .with_context(|| format!("{}: cannot open file", path.display()))?;
    file.write_all(text.as_bytes())
        .and_then(|()| file.flush())
        .with_context(|| format!("{}: cannot write file", path.display()))
}

/// Where results go.
#[derive(Debug, Clone)]
pub enum Output {
    /// Standard output.
    Stdout,
    /// A results file (appended, resumed).
    File(PathBuf),
}

/// What a campaign did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CampaignCounts {
    /// Trials in the list.
    pub trials: usize,
    /// Trials skipped: already in the results file.
    pub skipped: usize,
    /// Trials run that completed.
    pub ok: usize,
    /// Trials run that failed.
    pub failed: usize,
    /// Wall time of the run in s.
    pub wall_s: f64,
}

/// Runs the trial of index `index` of `trials` (one result line to `output`; skipped when
/// its id is already in the results file).
pub fn run_one(
    trials: &[Trial],
    trial_file: &Path,
    index: u64,
    config: Option<&Path>,
    output: &Output,
) -> anyhow::Result<CampaignCounts> {
    let trial =
        trials
            .iter()
            .find(|t| t.index == index)
            .ok_or_else(|| TrialFileError::NoSuchIndex {
                path: trial_file.to_path_buf(),
                index,
            })?;
    let mut counts = CampaignCounts {
        trials: 1,
        ..CampaignCounts::default()
    };
    if let Output::File(path) = output
        && read_results(path)?.0.contains_key(&trial.id)
    {
        counts.skipped = 1;
        return Ok(counts);
    }
    let start = Instant::now();
    let result = run_trial(
        trial,
        &parent_dir(trial_file),
        config,
        &mut MachineCache::default(),
    );
    let line = result_line(&result)?;
    match output {
        Output::Stdout => {
            let mut out = std::io::stdout().lock();
            writeln!(out, "{line}")
                .and_then(|()| out.flush())
                .context("cannot write to stdout")?;
        }
        Output::File(path) => append(path, &line, true)?,
    }
    if result.ok {
        counts.ok = 1;
    } else {
        counts.failed = 1;
    }
    counts.wall_s = start.elapsed().as_secs_f64();
    Ok(counts)
}

/// The directory of `file` (`.` for a bare name).
fn parent_dir(file: &Path) -> PathBuf {
    match file.parent() {
        Some(dir) if !dir.as_os_str().is_empty() => dir.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// Runs every trial of `trials` not yet in the results on `jobs` worker threads, with a
/// progress bar on a terminal.
pub fn run_all(
    trials: &[Trial],
    trial_file: &Path,
    jobs: usize,
    config: Option<&Path>,
    output: &Output,
) -> anyhow::Result<CampaignCounts> {
    let start = Instant::now();
    let (mut results, dirty) = match output {
        Output::File(path) => read_results(path)?,
        Output::Stdout => (BTreeMap::new(), false),
    };
    if let Output::File(path) = output
        && dirty
    {
        rewrite(path, &results)?;
    }
    let pending: Vec<&Trial> = trials
        .iter()
        .filter(|t| !results.contains_key(&t.id))
        .collect();
    let mut counts = CampaignCounts {
        trials: trials.len(),
        skipped: trials.len() - pending.len(),
        ..CampaignCounts::default()
    };
    let progress = progress_bar(pending.len() as u64);
    let trial_dir = parent_dir(trial_file);
    let next = AtomicUsize::new(0);
    let jobs = jobs.clamp(1, pending.len().max(1));
    let (sender, receiver) = mpsc::channel::<TrialResult>();
    let mut written: anyhow::Result<()> = Ok(());
    std::thread::scope(|scope| -> anyhow::Result<()> {
        for worker in 0..jobs {
            let sender = sender.clone();
            let (next, pending, trial_dir) = (&next, &pending, &trial_dir);
            std::thread::Builder::new()
                .name(format!("sweep-{worker}"))
                .stack_size(WORKER_STACK_BYTES)
                .spawn_scoped(scope, move || {
                    let mut machines = MachineCache::default();
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        let Some(trial) = pending.get(i) else { break };
                        let result = run_trial(trial, trial_dir, config, &mut machines);
                        if sender.send(result).is_err() {
                            break;
                        }
                    }
                })
                .context("cannot start a worker thread")?;
        }
        drop(sender);
        for result in receiver {
            if result.ok {
                counts.ok += 1;
            } else {
                counts.failed += 1;
            }
            progress.set_message(format!("{} failed", counts.failed));
            progress.inc(1);
            let line = match result_line(&result) {
                Ok(line) => line,
                Err(e) => {
                    written = Err(e);
                    continue;
                }
            };
            if let Output::File(path) = output
                && written.is_ok()
            {
                written = append(path, &line, false);
            }
            results.insert(result.id.clone(), (result.index, line));
        }
        Ok(())
    })?;
    progress.finish_and_clear();
    written?;
    match output {
        Output::File(path) => rewrite(path, &results)?,
        Output::Stdout => {
            let mut sorted: Vec<&(u64, String)> = results.values().collect();
            sorted.sort();
            let mut out = std::io::stdout().lock();
            for (_, line) in sorted {
                writeln!(out, "{line}").context("cannot write to stdout")?;
            }
            out.flush().context("cannot write to stdout")?;
        }
    }
    counts.wall_s = start.elapsed().as_secs_f64();
    Ok(counts)
}

/// A progress bar with the rate and the ETA on a terminal (stderr), else nothing.
fn progress_bar(len: u64) -> indicatif::ProgressBar {
    if !std::io::stderr().is_terminal() {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(len);
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "{bar:40} {pos}/{len} trials, {per_sec}, {msg}, elapsed {elapsed}, ETA {eta}",
    ) {
        bar.set_style(style);
    }
    bar.enable_steady_tick(Duration::from_millis(500));
    bar
}
