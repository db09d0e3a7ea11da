//! Opening a recording for replay or a report: the file read with
//! [`rsm_recordings::read_recording`], its damage turned into warnings, and the run's
//! configuration taken from inside it.
//!
//! A recording that is damaged at its end (a recorder killed mid-run: no summary, a cut
//! chunk) yields every complete message and a warning saying how many were lost, or that
//! the count is unknown because the summary is missing. Damage before the end (a bad chunk
//! CRC, an unknown schema version) and an empty or missing file are errors
//! ([`rsm_recordings::ReadError`]) that name the file.

use std::path::{Path, PathBuf};

use rsm_config::{Config, ConfigError};
use rsm_recordings::{Integrity, ReadError, Recording, read_recording};

/// A recording that was read, with what is wrong with it.
#[derive(Debug, Clone)]
pub struct LoadedRecording {
    /// The file.
    pub path: PathBuf,
    /// Its contents.
    pub recording: Recording,
    /// What the reader recovered from, one sentence each (empty for an intact file).
    pub warnings: Vec<String>,
}

/// A recording that was read but cannot serve the purpose.
#[derive(Debug, thiserror::Error)]
pub enum RecordingInputError {
    /// The recording has no `config.toml` attachment.
    #[error("recording {}: it holds no configuration (attachment `config.toml`)", path.display())]
    NoConfig {
        /// The file.
        path: PathBuf,
    },
    /// The stored configuration does not load (e.g. its machine data file is gone).
    #[error("recording {}: its stored configuration does not load", path.display())]
    Config {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: ConfigError,
    },
    /// A stream the operation needs has no samples.
    #[error("recording {}: stream {stream} has no samples; {purpose} needs it", path.display())]
    MissingStream {
        /// The file.
        path: PathBuf,
        /// The stream.
        stream: &'static str,
        /// What needs it.
        purpose: &'static str,
    },
}

/// Reads `path` and reports its damage as warnings ([`damage_warnings`]).
pub fn open_recording(path: &Path) -> Result<LoadedRecording, ReadError> {
    let recording = read_recording(path)?;
    let warnings = damage_warnings(path, &recording.integrity);
    Ok(LoadedRecording {
        path: path.to_owned(),
        recording,
        warnings,
    })
}

/// One sentence per defect of a recording: truncation (with the count of lost messages,
/// or that it is unknown without a summary), messages the summary lists but the file
/// lacks, and gaps or disorder in the sequence numbers of each stream.
pub fn damage_warnings(path: &Path, integrity: &Integrity) -> Vec<String> {
    let file = path.display();
    let read = integrity.messages_read;
    let mut warnings = Vec::new();
    match (&integrity.truncated, integrity.messages_lost) {
        (Some(reason), Some(lost)) => warnings.push(format!(
            "recording {file} is truncated ({reason}): recovered {read} complete messages, \
             {lost} lost"
        )),
        (Some(reason), None) => warnings.push(format!(
            "recording {file} is truncated ({reason}) and has no summary: recovered {read} \
             complete messages; how many were lost is unknown"
        )),
        (None, Some(lost)) if lost > 0 => warnings.push(format!(
            "recording {file}: its summary lists {} messages, {read} were read: {lost} lost",
            read + lost
        )),
        (None, _) => {}
    }
    for (stream, &missing) in &integrity.missing_seq {
        if missing > 0 {
            warnings.push(format!(
                "recording {file}: stream {}: {missing} sequence numbers missing (never \
                 published, e.g. the answers of a realtime controller that skipped a late \
                 measurement, or lost by the recorder)",
                stream.name()
            ));
        }
    }
    for (stream, &disorder) in &integrity.out_of_order_seq {
        if disorder > 0 {
            warnings.push(format!(
                "recording {file}: stream {}: {disorder} samples out of sequence order",
                stream.name()
            ));
        }
    }
    warnings
}

impl LoadedRecording {
    /// The run's configuration as stored in the recording: [`Config::from_toml`] of the
    /// attachment, relative paths resolved against the recording's directory (a recorder
    /// stores absolute paths; the committed reference recording stores paths relative to
    /// `recordings/` so that it loads from any clone).
    pub fn stored_config(&self) -> Result<Config, RecordingInputError> {
        let text =
            self.recording
                .config_toml
                .as_deref()
                .ok_or_else(|| RecordingInputError::NoConfig {
                    path: self.path.clone(),
                })?;
        Config::from_toml(text, &self.path).map_err(|source| RecordingInputError::Config {
            path: self.path.clone(),
            source,
        })
    }

    /// An error unless `stream` has samples.
    pub fn require(
        &self,
        stream: rsm_ipc::Stream,
        purpose: &'static str,
    ) -> Result<(), RecordingInputError> {
        if self.recording.count(stream) == 0 {
            return Err(RecordingInputError::MissingStream {
                path: self.path.clone(),
                stream: stream.name(),
                purpose,
            });
        }
        Ok(())
    }
}
