//! Reports of recordings (issue 6): the paper's figures as PNG files and `summary.json`.
//!
//! - [`data`]: the series and the summary taken from a recording.
//! - [`figures`]: drawing ([`figures::FIGURES`]: `currents.png` (Fig. 6/8), `voltage.png`
//!   (Fig. 7/9), `turnaround.png` (Fig. 10), `torque_speed.png`, `dc_link.png`).
//!
//! With a second recording the figures put the two runs side by side, the first left and
//! the second right (the paper: NMPC left, PI right), and `summary.json` holds the second
//! run's summary under `compare`.

pub mod data;
pub mod figures;

use std::path::{Path, PathBuf};

use rsm_recordings::ReadError;
use serde::Serialize;

use crate::replay::open_recording;
pub use data::{RunSeries, Summary};
pub use figures::{DrawError, FIGURES};

/// Name of the summary file in the output directory.
pub const SUMMARY_FILE: &str = "summary.json";

/// Failure to make a report.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// A recording could not be read.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// The output directory could not be created.
    #[error("cannot create the report directory {}: {source}", path.display())]
    Directory {
        /// The directory.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// A figure could not be drawn.
    #[error(transparent)]
    Draw(#[from] DrawError),
    /// The summary could not be written.
    #[error("cannot write {}: {source}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The summary could not be serialised.
    #[error("cannot serialise the summary")]
    Json(#[from] serde_json::Error),
}

/// `summary.json`: the first run's summary, and the second's under `compare`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SummaryFile {
    /// The first recording.
    #[serde(flatten)]
    pub run: Summary,
    /// The second recording (`--compare`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub compare: Option<Summary>,
}

/// What a report wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct ReportOutput {
    /// The figures, in [`FIGURES`] order.
    pub figures: Vec<PathBuf>,
    /// `summary.json`.
    pub summary_path: PathBuf,
    /// Its contents.
    pub summary: SummaryFile,
}

/// The default output directory of a report on `file`: `<file stem>-report` beside it.
pub fn default_out_dir(file: &Path) -> PathBuf {
    let stem = file
        .file_stem()
        .map_or_else(|| "recording".into(), |s| s.to_string_lossy().into_owned());
    file.with_file_name(format!("{stem}-report"))
}

/// Reads `file` (and `compare`), draws every figure into `out` and writes `summary.json`
/// there. The reader's warnings are in the summaries.
pub fn generate(
    file: &Path,
    compare: Option<&Path>,
    out: &Path,
) -> Result<ReportOutput, ReportError> {
    let read = |path: &Path| -> Result<(RunSeries, Summary), ReportError> {
        let loaded = open_recording(path)?;
        Ok(data::extract(path, &loaded.recording, &loaded.warnings))
    };
    let (first_series, first_summary) = read(file)?;
    let second = compare.map(read).transpose()?;
    let mut runs = vec![first_series];
    let mut compare_summary = None;
    if let Some((series, summary)) = second {
        runs.push(series);
        compare_summary = Some(summary);
    }
    std::fs::create_dir_all(out).map_err(|source| ReportError::Directory {
        path: out.to_owned(),
        source,
    })?;
    let mut figures = Vec::new();
    for (index, spec) in FIGURES.iter().enumerate() {
        let path = out.join(spec.file_name);
        figures::draw_figure(&path, index, &runs)?;
        figures.push(path);
    }
    let summary = SummaryFile {
        run: first_summary,
        compare: compare_summary,
    };
    let summary_path = out.join(SUMMARY_FILE);
    let text = serde_json::to_string_pretty(&summary)?;
    std::fs::write(&summary_path, text + "\n").map_err(|source| ReportError::Write {
        path: summary_path.clone(),
        source,
    })?;
    Ok(ReportOutput {
        figures,
        summary_path,
        summary,
    })
}
