//! `rsm-hil sweep report`: figures and a summary of a results file.
//!
//! - `rms_distribution.png`: the RMS current error of every completed trial per group
//!   (controller, and scenario when there are several): box of the quartiles, median line,
//!   whiskers to the extremes, every trial a dot.
//! - `rms_vs_<key>.png`: the RMS current error against each swept numeric parameter (an
//!   override key whose value differs between trials; the noise seed excluded), one
//!   colour per group.
//! - `summary.json`: counts, per group the RMS error's min/p50/mean/p90/max and the totals
//!   of hexagon violations and QP failures, the worst trials and the failed ones, each with
//!   the `rsm-hil simulate` command that reproduces it.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;
use serde::Serialize;
use serde_json::Value;

use super::plan::{CONTROLLER_KEY, SCENARIO_KEY, SEED_KEY, json_to_toml};
use super::run::TrialResult;

/// The metric of the figures.
pub const METRIC: &str = "rms_current_error_a";
/// Trials listed as the worst.
pub const WORST: usize = 10;

const FONT: &str = "sans-serif";
const WIDTH: u32 = 1000;
const HEIGHT: u32 = 600;
const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

/// A results file that cannot be reported, or a figure that cannot be drawn.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// The file could not be read.
    #[error("{}: cannot read file: {reason}", path.display())]
    Read {
        /// The results file.
        path: PathBuf,
        /// The operating system's reason.
        reason: std::io::Error,
    },
    /// A line (not the torn last one) is no result.
    #[error("{}: line {line}: {message}", path.display())]
    Invalid {
        /// The results file.
        path: PathBuf,
        /// Line number from 1.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// Writing the output failed.
    #[error("{}: {reason}", path.display())]
    Write {
        /// The file or directory.
        path: PathBuf,
        /// What failed.
        reason: String,
    },
}

impl ReportError {
    /// Whether the results file is at fault (not the output).
    pub fn is_bad_input(&self) -> bool {
        matches!(self, Self::Read { .. } | Self::Invalid { .. })
    }
}

/// Statistics of a metric over a group.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Stats {
    /// Smallest.
    pub min: f64,
    /// Median (nearest rank).
    pub p50: f64,
    /// Mean.
    pub mean: f64,
    /// 90th percentile (nearest rank).
    pub p90: f64,
    /// Largest.
    pub max: f64,
}

/// One group of trials.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GroupSummary {
    /// `controller` or `controller / scenario`.
    pub group: String,
    /// Trials of the group.
    pub trials: usize,
    /// Completed trials.
    pub ok: usize,
    /// Failed trials.
    pub failed: usize,
    /// RMS current error of the completed trials in A (`None` without any).
    pub rms_current_error_a: Option<Stats>,
    /// Sum of `hexagon_violations`.
    pub hexagon_violations: u64,
    /// Sum of `qp_failures`.
    pub qp_failures: u64,
    /// Completed trials with a hexagon violation or a QP failure.
    pub trials_with_violations: usize,
}

/// A listed trial.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ListedTrial {
    /// Id.
    pub id: String,
    /// Index.
    pub index: u64,
    /// Group.
    pub group: String,
    /// RMS current error in A (completed trials).
    pub rms_current_error_a: Option<f64>,
    /// The error (failed trials).
    pub error: Option<String>,
    /// The command that reproduces it.
    pub command: String,
}

/// `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SweepSummary {
    /// The results file.
    pub results: String,
    /// Trials in it.
    pub trials: usize,
    /// Completed.
    pub ok: usize,
    /// Failed.
    pub failed: usize,
    /// The metric of the figures.
    pub metric: &'static str,
    /// Per group.
    pub groups: Vec<GroupSummary>,
    /// The swept numeric parameters (one figure each).
    pub parameters: Vec<String>,
    /// The completed trials of largest RMS error, worst first.
    pub worst: Vec<ListedTrial>,
    /// The failed trials.
    pub failures: Vec<ListedTrial>,
    /// The figures written.
    pub figures: Vec<String>,
}

/// Reads a results file; a torn last line is ignored.
pub fn read_results(path: &Path) -> Result<Vec<TrialResult>, ReportError> {
    let text = std::fs::read_to_string(path).map_err(|reason| ReportError::Read {
        path: path.to_path_buf(),
        reason,
    })?;
    let complete = text.ends_with('\n');
    let lines: Vec<&str> = text.lines().collect();
    let mut results = Vec::new();
    for (i, line) in lines.iter().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        match serde_json::from_str::<TrialResult>(line) {
            Ok(r) => results.push(r),
            Err(_) if i + 1 == lines.len() && !complete => {}
            Err(e) => {
                return Err(ReportError::Invalid {
                    path: path.to_path_buf(),
                    line: i + 1,
                    message: e.to_string(),
                });
            }
        }
    }
    results.sort_by(|a, b| (a.index, &a.id).cmp(&(b.index, &b.id)));
    Ok(results)
}

/// `value` quoted for a POSIX shell (single quotes).
fn shell_quote(value: &str) -> String {
    let plain = !value.is_empty()
        && value
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "_-./=+,:@".contains(c));
    if plain {
        value.to_owned()
    } else {
        format!("'{}'", value.replace('\'', r"'\''"))
    }
}

/// The `rsm-hil simulate` command that reruns `result`.
pub fn reproduce_command(result: &TrialResult) -> String {
    let config = result.config.as_deref().unwrap_or("config/default.toml");
    let mut command = format!("rsm-hil simulate --config {}", shell_quote(config));
    for (key, value) in &result.overrides {
        let text = json_to_toml(value).map_or_else(|| value.to_string(), |v| v.to_string());
        command.push_str(" --set ");
        command.push_str(&shell_quote(&format!("{key}={text}")));
    }
    command.push_str(" --json");
    command
}

fn metric_of(result: &TrialResult, name: &str) -> Option<f64> {
    result.metrics.as_ref()?.get(name)?.as_f64()
}

fn count_of(result: &TrialResult, name: &str) -> u64 {
    result
        .metrics
        .as_ref()
        .and_then(|m| m.get(name))
        .and_then(Value::as_u64)
        .unwrap_or(0)
}

fn string_override(result: &TrialResult, key: &str) -> Option<String> {
    result
        .overrides
        .get(key)
        .and_then(Value::as_str)
        .map(str::to_owned)
}

/// The group of `result`: its controller, and its scenario when `by_scenario`.
fn group_of(result: &TrialResult, by_scenario: bool) -> String {
    let controller = result
        .metrics
        .as_ref()
        .and_then(|m| m.get("controller"))
        .and_then(Value::as_str)
        .map(str::to_owned)
        .or_else(|| string_override(result, CONTROLLER_KEY))
        .unwrap_or_else(|| "(base controller)".to_owned());
    if by_scenario {
        let scenario = string_override(result, SCENARIO_KEY)
            .or_else(|| {
                result
                    .metrics
                    .as_ref()
                    .and_then(|m| m.get("scenario"))
                    .and_then(Value::as_str)
                    .map(str::to_owned)
            })
            .unwrap_or_else(|| "(base scenario)".to_owned());
        format!("{controller} / {scenario}")
    } else {
        controller
    }
}

/// Nearest-rank percentile of sorted values.
fn percentile(sorted: &[f64], q: f64) -> f64 {
    let rank = ((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len().max(1));
    sorted.get(rank - 1).copied().unwrap_or(f64::NAN)
}

fn stats(values: &[f64]) -> Option<Stats> {
    let mut sorted: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
    if sorted.is_empty() {
        return None;
    }
    sorted.sort_by(f64::total_cmp);
    Some(Stats {
        min: sorted[0],
        p50: percentile(&sorted, 0.5),
        mean: sorted.iter().sum::<f64>() / sorted.len() as f64,
        p90: percentile(&sorted, 0.9),
        max: sorted[sorted.len() - 1],
    })
}

/// The override keys whose numeric values differ between trials (the seed excluded).
fn swept_parameters(results: &[TrialResult]) -> Vec<String> {
    let mut values: BTreeMap<&str, BTreeSet<u64>> = BTreeMap::new();
    let mut numeric: BTreeMap<&str, bool> = BTreeMap::new();
    for r in results {
        for (key, value) in &r.overrides {
            let is_number = value.is_number();
            let entry = numeric.entry(key).or_insert(true);
            *entry &= is_number;
            if let Some(x) = value.as_f64() {
                values.entry(key).or_default().insert(x.to_bits());
            }
        }
    }
    values
        .into_iter()
        .filter(|(key, set)| {
            *key != SEED_KEY && set.len() > 1 && numeric.get(key).copied().unwrap_or(false)
        })
        .map(|(key, _)| key.to_owned())
        .collect()
}

/// A file name for the figure of `key`.
fn figure_name(key: &str) -> String {
    let safe: String = key
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    format!("rms_vs_{safe}.png")
}

/// Writes the figures and `summary.json` of `results` (the file `path`) into `out_dir`.
pub fn report(path: &Path, out_dir: &Path) -> Result<SweepSummary, ReportError> {
    let results = read_results(path)?;
    std::fs::create_dir_all(out_dir).map_err(|e| ReportError::Write {
        path: out_dir.to_path_buf(),
        reason: format!("cannot create directory: {e}"),
    })?;
    let scenarios: BTreeSet<String> = results
        .iter()
        .map(|r| string_override(r, SCENARIO_KEY).unwrap_or_default())
        .collect();
    let by_scenario = scenarios.len() > 1;
    let groups_of: Vec<String> = results.iter().map(|r| group_of(r, by_scenario)).collect();
    let group_names: BTreeSet<&String> = groups_of.iter().collect();

    let mut groups = Vec::new();
    let mut series: Vec<(String, Vec<(usize, f64)>)> = Vec::new();
    for name in &group_names {
        let members: Vec<(usize, &TrialResult)> = results
            .iter()
            .enumerate()
            .filter(|(i, _)| groups_of.get(*i) == Some(*name))
            .collect();
        let ok: Vec<(usize, f64)> = members
            .iter()
            .filter(|(_, r)| r.ok)
            .filter_map(|(i, r)| metric_of(r, METRIC).map(|v| (*i, v)))
            .collect();
        let rms: Vec<f64> = ok.iter().map(|p| p.1).collect();
        groups.push(GroupSummary {
            group: (*name).clone(),
            trials: members.len(),
            ok: members.iter().filter(|(_, r)| r.ok).count(),
            failed: members.iter().filter(|(_, r)| !r.ok).count(),
            rms_current_error_a: stats(&rms),
            hexagon_violations: members
                .iter()
                .map(|(_, r)| count_of(r, "hexagon_violations"))
                .sum(),
            qp_failures: members
                .iter()
                .map(|(_, r)| count_of(r, "qp_failures"))
                .sum(),
            trials_with_violations: members
                .iter()
                .filter(|(_, r)| {
                    r.ok && (count_of(r, "hexagon_violations") > 0
                        || count_of(r, "qp_failures") > 0)
                })
                .count(),
        });
        series.push(((*name).clone(), ok));
    }

    let listed = |i: usize, r: &TrialResult| ListedTrial {
        id: r.id.clone(),
        index: r.index,
        group: groups_of.get(i).cloned().unwrap_or_default(),
        rms_current_error_a: metric_of(r, METRIC),
        error: r.error.clone(),
        command: reproduce_command(r),
    };
    let mut ranked: Vec<(usize, &TrialResult, f64)> = results
        .iter()
        .enumerate()
        .filter(|(_, r)| r.ok)
        .filter_map(|(i, r)| metric_of(r, METRIC).map(|v| (i, r, v)))
        .collect();
    ranked.sort_by(|a, b| b.2.total_cmp(&a.2).then(a.1.index.cmp(&b.1.index)));
    let worst: Vec<ListedTrial> = ranked
        .iter()
        .take(WORST)
        .map(|(i, r, _)| listed(*i, r))
        .collect();
    let failures: Vec<ListedTrial> = results
        .iter()
        .enumerate()
        .filter(|(_, r)| !r.ok)
        .map(|(i, r)| listed(i, r))
        .collect();

    register_fonts()?;
    let mut figures = Vec::new();
    let file = out_dir.join("rms_distribution.png");
    draw_distribution(&file, &series).map_err(|reason| ReportError::Write {
        path: file.clone(),
        reason,
    })?;
    figures.push("rms_distribution.png".to_owned());
    let parameters = swept_parameters(&results);
    for key in &parameters {
        let name = figure_name(key);
        let file = out_dir.join(&name);
        let points: Vec<(String, Vec<(f64, f64)>)> = series
            .iter()
            .map(|(group, members)| {
                let xy = members
                    .iter()
                    .filter_map(|&(i, y)| {
                        let x = results.get(i)?.overrides.get(key)?.as_f64()?;
                        Some((x, y))
                    })
                    .collect();
                (group.clone(), xy)
            })
            .collect();
        draw_scatter(&file, key, &points).map_err(|reason| ReportError::Write {
            path: file.clone(),
            reason,
        })?;
        figures.push(name);
    }

    let summary = SweepSummary {
        results: path.display().to_string(),
        trials: results.len(),
        ok: results.iter().filter(|r| r.ok).count(),
        failed: results.iter().filter(|r| !r.ok).count(),
        metric: METRIC,
        groups,
        parameters,
        worst,
        failures,
        figures,
    };
    let json_path = out_dir.join("summary.json");
    let text = serde_json::to_string_pretty(&summary).map_err(|e| ReportError::Write {
        path: json_path.clone(),
        reason: e.to_string(),
    })?;
    std::fs::write(&json_path, format!("{text}\n")).map_err(|e| ReportError::Write {
        path: json_path.clone(),
        reason: e.to_string(),
    })?;
    Ok(summary)
}

fn register_fonts() -> Result<(), ReportError> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular()).is_ok()
            && plotters::style::register_font(FONT, FontStyle::Bold, dejavu::sans::bold()).is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(ReportError::Write {
            path: PathBuf::from("(font)"),
            reason: "the embedded font (DejaVu Sans) could not be loaded".to_owned(),
        })
    }
}

type Area<'b> = DrawingArea<BitMapBackend<'b>, Shift>;

/// `[lo, hi]` of `values` widened by 5 % (a unit span when flat).
fn padded(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if lo > hi {
        return (0.0, 1.0);
    }
    let span = hi - lo;
    let pad = if span > 0.0 {
        0.05 * span
    } else {
        0.5_f64.max(0.05 * lo.abs())
    };
    (lo - pad, hi + pad)
}

fn titled<'b>(path: &'b Path, caption: &str) -> Result<Area<'b>, String> {
    let root = BitMapBackend::new(path, (WIDTH, HEIGHT)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let (top, body) = root.split_vertically(40);
    top.titled(caption, (FONT, 22).into_font().style(FontStyle::Bold))
        .map_err(|e| e.to_string())?;
    Ok(body)
}

/// Deterministic jitter in [-0.5, 0.5) of member `i`.
fn jitter(i: usize) -> f64 {
    (super::plan::splitmix64(i as u64) >> 11) as f64 / (1u64 << 53) as f64 - 0.5
}

fn draw_distribution(path: &Path, series: &[(String, Vec<(usize, f64)>)]) -> Result<(), String> {
    let area = titled(path, "RMS current error per trial, by group")?;
    let (y0, y1) = padded(series.iter().flat_map(|(_, m)| m.iter().map(|p| p.1)));
    let (y0, y1) = (y0.max(0.0), y1);
    let n = series.len().max(1);
    let labels: Vec<String> = series
        .iter()
        .map(|(g, m)| format!("{g} ({})", m.len()))
        .collect();
    let mut chart = ChartBuilder::on(&area)
        .margin(15)
        .x_label_area_size(50)
        .y_label_area_size(80)
        .build_cartesian_2d(-0.5..(n as f64 - 0.5), y0..y1)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(n)
        .x_label_formatter(&|x| {
            let i = x.round();
            if (x - i).abs() < 1e-6 && i >= 0.0 {
                labels.get(i as usize).cloned().unwrap_or_default()
            } else {
                String::new()
            }
        })
        .y_desc("RMS |i_ref - i| [A]")
        .label_style((FONT, 14))
        .axis_desc_style((FONT, 16))
        .draw()
        .map_err(|e| e.to_string())?;
    for (g, (_, members)) in series.iter().enumerate() {
        let color = PALETTE[g % PALETTE.len()];
        let x = g as f64;
        let mut values: Vec<f64> = members.iter().map(|p| p.1).collect();
        values.sort_by(f64::total_cmp);
        if let (Some(&lo), Some(&hi)) = (values.first(), values.last()) {
            let (q1, q2, q3) = (
                percentile(&values, 0.25),
                percentile(&values, 0.5),
                percentile(&values, 0.75),
            );
            let stroke = color.stroke_width(2);
            chart
                .draw_series([
                    Rectangle::new([(x - 0.25, q1), (x + 0.25, q3)], color.mix(0.15).filled()),
                    Rectangle::new([(x - 0.25, q1), (x + 0.25, q3)], stroke),
                ])
                .map_err(|e| e.to_string())?;
            chart
                .draw_series([
                    PathElement::new([(x - 0.25, q2), (x + 0.25, q2)], color.stroke_width(3)),
                    PathElement::new([(x, q3), (x, hi)], stroke),
                    PathElement::new([(x, q1), (x, lo)], stroke),
                    PathElement::new([(x - 0.1, hi), (x + 0.1, hi)], stroke),
                    PathElement::new([(x - 0.1, lo), (x + 0.1, lo)], stroke),
                ])
                .map_err(|e| e.to_string())?;
        }
        chart
            .draw_series(
                members.iter().map(|&(i, y)| {
                    Circle::new((x + 0.35 * jitter(i), y), 3, color.mix(0.7).filled())
                }),
            )
            .map_err(|e| e.to_string())?;
    }
    area.present().map_err(|e| e.to_string())
}

fn draw_scatter(
    path: &Path,
    key: &str,
    series: &[(String, Vec<(f64, f64)>)],
) -> Result<(), String> {
    let area = titled(path, &format!("RMS current error against {key}"))?;
    let (x0, x1) = padded(series.iter().flat_map(|(_, p)| p.iter().map(|p| p.0)));
    let (y0, y1) = padded(series.iter().flat_map(|(_, p)| p.iter().map(|p| p.1)));
    let mut chart = ChartBuilder::on(&area)
        .margin(15)
        .x_label_area_size(50)
        .y_label_area_size(80)
        .build_cartesian_2d(x0..x1, y0.max(0.0)..y1)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc(key)
        .y_desc("RMS |i_ref - i| [A]")
        .label_style((FONT, 14))
        .axis_desc_style((FONT, 16))
        .draw()
        .map_err(|e| e.to_string())?;
    for (g, (group, points)) in series.iter().enumerate() {
        let color = PALETTE[g % PALETTE.len()];
        chart
            .draw_series(
                points
                    .iter()
                    .map(move |&p| Circle::new(p, 4, color.mix(0.8).filled())),
            )
            .map_err(|e| e.to_string())?
            .label(group.as_str())
            .legend(move |(x, y)| Circle::new((x + 10, y), 4, color.filled()));
    }
    chart
        .configure_series_labels()
        .label_font((FONT, 14))
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(|e| e.to_string())?;
    area.present().map_err(|e| e.to_string())
}
