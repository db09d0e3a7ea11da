//! Writing an in-process lockstep run ([`crate::simulation`]) into a recording laid out as
//! the HIL recorder lays out a lockstep run: every stream on its channel, the resolved
//! configuration inside, log times equal to the sampling instant of the cycle (simulated
//! time).
//!
//! Per cycle k: `Setpoint` k, `Measurement` k, `Actuation` k, `ControllerState` k,
//! `PlantTruth` k and a `CycleTiming` k. In one process there is no transport: the
//! `CycleTiming` has the controller's `feedback` call as its turnaround (controller receive
//! at the sampling instant, transport 0) and the actuation's `t_ctrl_rx_ns`/`t_ctrl_tx_ns`
//! are filled the same way. Timing fields are the only ones that differ between two
//! recordings of the same configuration.

use std::path::{Component, Path, PathBuf};

use rsm_config::Config;
use rsm_ipc::CycleTiming;
use rsm_recordings::writer::{CreateError, FinishError, WriteError};
use rsm_recordings::{RecordingInfo, RecordingWriter, WriterOptions, WrittenCounts};

use crate::simulation::CycleRecord;

/// Failure to write a recording of a run.
#[derive(Debug, thiserror::Error)]
pub enum RecordRunError {
    /// The file could not be started.
    #[error(transparent)]
    Create(#[from] CreateError),
    /// A message could not be written.
    #[error(transparent)]
    Write(#[from] WriteError),
    /// The file could not be finished.
    #[error(transparent)]
    Finish(#[from] FinishError),
}

/// The [`CycleTiming`] of an in-process cycle (module documentation).
pub fn in_process_timing(record: &CycleRecord) -> CycleTiming {
    let t_sample_ns = record.measurement.t_sample_ns;
    let t_tx_ns = t_sample_ns.saturating_add(record.feedback_call_ns);
    CycleTiming {
        seq: record.measurement.seq,
        t_sample_ns,
        t_ctrl_rx_ns: t_sample_ns,
        t_ctrl_tx_ns: t_tx_ns,
        t_act_rx_ns: t_tx_ns,
        turnaround_ns: record.feedback_call_ns,
        transport_in_ns: 0,
        ekf_ns: record.actuation.ekf_ns,
        feedback_ns: record.actuation.feedback_ns,
        transport_out_ns: 0,
        flags: 0,
        ..CycleTiming::default()
    }
}

/// Writes `records` (cycles `k = 0, 1, ...` of a lockstep run whose resolved configuration
/// is `config_toml`) to `path`.
pub fn write_run_recording(
    path: &Path,
    run_id: &str,
    config_toml: String,
    records: &[CycleRecord],
    options: &WriterOptions,
) -> Result<WrittenCounts, RecordRunError> {
    let info = RecordingInfo {
        run_id: run_id.to_owned(),
        config_toml,
    };
    let mut writer = RecordingWriter::create(path, &info, options)?;
    for record in records {
        let t_ns = record.measurement.t_sample_ns;
        let timing = in_process_timing(record);
        let mut actuation = record.actuation;
        actuation.t_ctrl_rx_ns = timing.t_ctrl_rx_ns;
        actuation.t_ctrl_tx_ns = timing.t_ctrl_tx_ns;
        writer.write(&record.setpoint, t_ns)?;
        writer.write(&record.measurement, t_ns)?;
        writer.write(&actuation, t_ns)?;
        writer.write(&record.state, t_ns)?;
        writer.write(&record.truth, t_ns)?;
        writer.write(&timing, t_ns)?;
    }
    Ok(writer.finish()?)
}

/// `config` as TOML with its file paths (`machine.data_file`,
/// `controller.model.flux_fit_file`, `run.scenarios_directory`, `recording.directory`)
/// relative to `dir`, so that a recording stored in `dir` finds them from any clone of the
/// repository ([`super::LoadedRecording::stored_config`] resolves them against the
/// recording's directory). Paths that share no prefix with `dir` stay absolute.
pub fn config_toml_relative_to(config: &Config, dir: &Path) -> Result<String, toml::ser::Error> {
    let mut relative = config.clone();
    let rel = |p: &mut PathBuf| {
        if let Some(r) = relative_path(p, dir) {
            *p = r;
        }
    };
    rel(&mut relative.machine.data_file);
    rel(&mut relative.controller.model.flux_fit_file);
    rel(&mut relative.run.scenarios_directory);
    rel(&mut relative.recording.directory);
    relative.to_toml_string()
}

/// `path` relative to `base` (both absolute and normalised), through `..` where needed;
/// `None` if either is relative, they share only the root, or they are equal.
fn relative_path(path: &Path, base: &Path) -> Option<PathBuf> {
    if !path.is_absolute() || !base.is_absolute() || path == base {
        return None;
    }
    let p: Vec<Component<'_>> = path.components().collect();
    let b: Vec<Component<'_>> = base.components().collect();
    let common = p.iter().zip(&b).take_while(|(x, y)| x == y).count();
    if common <= 1 {
        return None;
    }
    let mut out = PathBuf::new();
    for _ in common..b.len() {
        out.push("..");
    }
    for c in p.get(common..).unwrap_or_default() {
        out.push(c);
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn relative_paths_climb_to_the_common_prefix() {
        let r = relative_path(
            Path::new("/work/main/config/rsm_fem.json"),
            Path::new("/work/main/recordings"),
        );
        assert_eq!(r, Some(PathBuf::from("../config/rsm_fem.json")));
        let r = relative_path(
            Path::new("/work/main/recordings/x"),
            Path::new("/work/main"),
        );
        assert_eq!(r, Some(PathBuf::from("recordings/x")));
        assert_eq!(relative_path(Path::new("/a/b"), Path::new("/a/b")), None);
        assert_eq!(relative_path(Path::new("/x/y"), Path::new("/z")), None);
        assert_eq!(relative_path(Path::new("x/y"), Path::new("/z")), None);
    }
}
