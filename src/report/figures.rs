//! Drawing the figures: PNG files through plotters' bitmap backend, text in DejaVu Sans
//! embedded in the binary (the `dejavu` crate, rendered by `ab_glyph`), so no system font
//! and no fontconfig are needed.
//!
//! A figure is a grid: one column per run (the first recording left, `--compare`'s right,
//! as the paper puts the NMPC left and the PI right), one row per panel.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;

use super::data::{RunSeries, Series};

/// Font family name the figures use (registered from the embedded font).
const FONT: &str = "sans-serif";
/// Pixel size of one panel.
const PANEL_W: u32 = 900;
const PANEL_H: u32 = 320;
/// Height of the figure's caption strip.
const CAPTION_H: u32 = 40;
/// Width of a histogram bin in us.
const HISTOGRAM_BIN_US: f64 = 5.0;
/// Most bins a histogram draws.
const HISTOGRAM_MAX_BINS: usize = 120;

/// Failure to draw a figure.
#[derive(Debug, thiserror::Error)]
pub enum DrawError {
    /// The embedded font could not be registered.
    #[error("the embedded font (DejaVu Sans) could not be loaded")]
    Font,
    /// plotters failed.
    #[error("cannot draw {}: {reason}", path.display())]
    Draw {
        /// The figure's file.
        path: PathBuf,
        /// plotters' message.
        reason: String,
    },
}

/// Registers the embedded font once.
fn register_fonts() -> Result<(), DrawError> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular()).is_ok()
            && plotters::style::register_font(FONT, FontStyle::Bold, dejavu::sans::bold()).is_ok()
    });
    if ok { Ok(()) } else { Err(DrawError::Font) }
}

/// A line of a panel.
struct Line<'a> {
    label: &'a str,
    color: RGBColor,
    points: &'a Series,
}

/// A panel: lines against time, or a histogram.
enum Panel<'a> {
    Lines {
        title: &'a str,
        y_label: &'a str,
        lines: Vec<Line<'a>>,
        /// Top of the y axis if not the data's (larger values are off scale).
        y_max: Option<f64>,
    },
    Histogram {
        title: &'a str,
        values_us: Vec<f64>,
        budget_us: f64,
        /// Right end of the x axis; larger values are counted in the legend.
        x_max_us: f64,
    },
}

const REFERENCE: RGBColor = RGBColor(0, 0, 0);
const MEASURED: RGBColor = RGBColor(31, 119, 180);
const LIMIT: RGBColor = RGBColor(214, 39, 40);
const SECOND: RGBColor = RGBColor(44, 160, 44);

/// A figure of the report: its file name and what it shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FigureSpec {
    /// File name in the output directory.
    pub file_name: &'static str,
    /// Caption.
    pub caption: &'static str,
}

/// The figures, in order.
pub const FIGURES: [FigureSpec; 5] = [
    FigureSpec {
        file_name: "currents.png",
        caption: "Currents i_d, i_q and their references (paper Fig. 6, 8)",
    },
    FigureSpec {
        file_name: "voltage.png",
        caption: "|u_ref| against the limit u_dc/sqrt(3) (paper Fig. 7, 9)",
    },
    FigureSpec {
        file_name: "turnaround.png",
        caption: "Turnaround per cycle against the budget, and its histogram (paper Fig. 10)",
    },
    FigureSpec {
        file_name: "torque_speed.png",
        caption: "Torque and speed",
    },
    FigureSpec {
        file_name: "dc_link.png",
        caption: "DC-link voltage",
    },
];

/// The turnaround axis: up to twice the budget, or to the 99th percentile if that is
/// larger, so that a few host stalls of milliseconds do not flatten the rest.
fn turnaround_scale_us(values_us: &[f64], budget_us: f64) -> f64 {
    let mut sorted: Vec<f64> = values_us
        .iter()
        .copied()
        .filter(|v| v.is_finite())
        .collect();
    sorted.sort_by(f64::total_cmp);
    let p99 = sorted
        .get((sorted.len() as f64 * 0.99) as usize)
        .copied()
        .unwrap_or(0.0);
    let max = sorted.last().copied().unwrap_or(0.0);
    (2.0 * budget_us)
        .max(p99 * 1.1)
        .min(max.max(budget_us) * 1.05)
}

fn panels<'a>(figure: usize, run: &'a RunSeries, budget: &'a Series) -> Vec<Panel<'a>> {
    let i_label = if run.i_is_true {
        "i (true)"
    } else {
        "i (measured)"
    };
    let line = |label, color, points| Line {
        label,
        color,
        points,
    };
    match figure {
        0 => vec![
            Panel::Lines {
                title: "d axis",
                y_label: "i_d [A]",
                lines: vec![
                    line("i_d*", REFERENCE, &run.i_ref_a[0]),
                    line(i_label, MEASURED, &run.i_a[0]),
                ],
                y_max: None,
            },
            Panel::Lines {
                title: "q axis",
                y_label: "i_q [A]",
                lines: vec![
                    line("i_q*", REFERENCE, &run.i_ref_a[1]),
                    line(i_label, MEASURED, &run.i_a[1]),
                ],
                y_max: None,
            },
        ],
        1 => vec![Panel::Lines {
            title: "voltage magnitude",
            y_label: "|u| [V]",
            lines: vec![
                line("|u_ref|", MEASURED, &run.u_ref_abs_v),
                line("u_dc/sqrt(3)", LIMIT, &run.u_limit_v),
            ],
            y_max: None,
        }],
        2 => {
            let values_us: Vec<f64> = run.turnaround_us.iter().map(|p| p.1).collect();
            let scale_us = turnaround_scale_us(&values_us, run.budget_us);
            vec![
                Panel::Lines {
                    title: "turnaround per cycle",
                    y_label: "turnaround [us]",
                    lines: vec![
                        line("turnaround", MEASURED, &run.turnaround_us),
                        line("budget", LIMIT, budget),
                    ],
                    y_max: Some(scale_us),
                },
                Panel::Histogram {
                    title: "turnaround histogram",
                    values_us,
                    budget_us: run.budget_us,
                    x_max_us: scale_us,
                },
            ]
        }
        3 => vec![
            Panel::Lines {
                title: "RSM torque",
                y_label: "torque [N m]",
                lines: vec![
                    line("reference", REFERENCE, &run.torque_ref_nm),
                    line("torque (true)", MEASURED, &run.torque_nm),
                ],
                y_max: None,
            },
            Panel::Lines {
                title: "mechanical speed",
                y_label: "speed [rad/s]",
                lines: vec![line("omega_m", SECOND, &run.speed_rad_s)],
                y_max: None,
            },
        ],
        _ => vec![Panel::Lines {
            title: "DC link",
            y_label: "u_dc [V]",
            lines: vec![line("u_dc", SECOND, &run.u_dc_v)],
            y_max: None,
        }],
    }
}

/// The budget as a line over the run's time span.
fn budget_line(run: &RunSeries) -> Series {
    let span = run.turnaround_us.first().zip(run.turnaround_us.last());
    span.map_or_else(Vec::new, |(a, b)| {
        vec![(a.0, run.budget_us), (b.0, run.budget_us)]
    })
}

/// Draws figure `index` of [`FIGURES`] for `runs` (columns) into `path`.
pub fn draw_figure(path: &Path, index: usize, runs: &[RunSeries]) -> Result<(), DrawError> {
    register_fonts()?;
    let spec = FIGURES.get(index).copied().unwrap_or(FIGURES[0]);
    let budgets: Vec<Series> = runs.iter().map(budget_line).collect();
    let columns: Vec<Vec<Panel<'_>>> = runs
        .iter()
        .zip(&budgets)
        .map(|(run, budget)| panels(index, run, budget))
        .collect();
    let rows = columns.first().map_or(1, Vec::len);
    let cols = runs.len().max(1);
    let width = PANEL_W * cols as u32;
    let height = CAPTION_H + PANEL_H * rows as u32;
    let fail = |reason: String| DrawError::Draw {
        path: path.to_owned(),
        reason,
    };
    let root = BitMapBackend::new(path, (width, height)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| fail(e.to_string()))?;
    let (caption, body) = root.split_vertically(CAPTION_H);
    caption
        .titled(spec.caption, (FONT, 24).into_font().style(FontStyle::Bold))
        .map_err(|e| fail(e.to_string()))?;
    let cells = body.split_evenly((rows, cols));
    for (column, (run, panels)) in runs.iter().zip(&columns).enumerate() {
        for (row, panel) in panels.iter().enumerate() {
            let Some(cell) = cells.get(row * cols + column) else {
                continue;
            };
            let title = format!("{}: {}", run.title, panel_title(panel));
            draw_panel(cell, &title, panel).map_err(fail)?;
        }
    }
    root.present().map_err(|e| fail(e.to_string()))
}

fn panel_title<'a>(panel: &Panel<'a>) -> &'a str {
    match panel {
        Panel::Lines { title, .. } | Panel::Histogram { title, .. } => title,
    }
}

/// `[min, max]` of `values` widened by 5 % (and to a unit span when flat); `None` if empty.
fn padded_range(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if lo > hi {
        return None;
    }
    let span = hi - lo;
    let pad = if span > 0.0 {
        0.05 * span
    } else {
        0.5_f64.max(0.05 * lo.abs())
    };
    Some((lo - pad, hi + pad))
}

type Area<'b> = DrawingArea<BitMapBackend<'b>, Shift>;

fn draw_panel(area: &Area<'_>, title: &str, panel: &Panel<'_>) -> Result<(), String> {
    match panel {
        Panel::Lines {
            y_label,
            lines,
            y_max,
            ..
        } => draw_lines(area, title, y_label, lines, *y_max),
        Panel::Histogram {
            values_us,
            budget_us,
            x_max_us,
            ..
        } => draw_histogram(area, title, values_us, *budget_us, *x_max_us),
    }
}

fn no_data(area: &Area<'_>, title: &str) -> Result<(), String> {
    let style = (FONT, 18).into_font().color(&BLACK);
    area.draw_text(
        &format!("{title}: no data in the recording"),
        &style,
        (40, 40),
    )
    .map_err(|e| e.to_string())
}

fn draw_lines(
    area: &Area<'_>,
    title: &str,
    y_label: &str,
    lines: &[Line<'_>],
    y_max: Option<f64>,
) -> Result<(), String> {
    let xs = padded_range(lines.iter().flat_map(|l| l.points.iter().map(|p| p.0)));
    let ys = padded_range(
        lines
            .iter()
            .flat_map(|l| l.points.iter().map(|p| p.1))
            .map(|y| y_max.map_or(y, |m| y.min(m))),
    );
    let (Some((x0, x1)), Some((y0, y1))) = (xs, ys) else {
        return no_data(area, title);
    };
    let mut chart = ChartBuilder::on(area)
        .caption(title, (FONT, 18))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("t [s]")
        .y_desc(y_label)
        .label_style((FONT, 14))
        .axis_desc_style((FONT, 16))
        .draw()
        .map_err(|e| e.to_string())?;
    let (plot_width_px, _) = chart.plotting_area().dim_in_pixel();
    for line in lines.iter().filter(|l| !l.points.is_empty()) {
        let color = line.color;
        // Values above the axis are drawn at its top (off scale).
        let points = line.points.iter().map(move |&(x, y)| (x, y.min(y1)));
        // A series denser than the pixels is drawn 1 px wide: a thicker polyline grows
        // miter spikes at its sharp turns, far outside the plotting area (turnaround
        // spikes of one cycle).
        let width = if line.points.len() > plot_width_px as usize {
            1
        } else {
            2
        };
        chart
            .draw_series(LineSeries::new(points, color.stroke_width(width)))
            .map_err(|e| e.to_string())?
            .label(line.label)
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], color.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .label_font((FONT, 14))
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(|e| e.to_string())
}

fn draw_histogram(
    area: &Area<'_>,
    title: &str,
    values_us: &[f64],
    budget_us: f64,
    x_max_us: f64,
) -> Result<(), String> {
    if values_us.is_empty() {
        return no_data(area, title);
    }
    let bin_us = (x_max_us / HISTOGRAM_MAX_BINS as f64).max(HISTOGRAM_BIN_US);
    let bins = ((x_max_us / bin_us).ceil() as usize).clamp(1, HISTOGRAM_MAX_BINS);
    let mut counts = vec![0u64; bins];
    let mut off_scale = 0u64;
    for &v in values_us {
        let bin = (v / bin_us).floor().max(0.0) as usize;
        match counts.get_mut(bin) {
            Some(c) => *c += 1,
            None => off_scale += 1,
        }
    }
    let top = counts.iter().copied().max().unwrap_or(1).max(1) as f64 * 1.1;
    let x1 = bins as f64 * bin_us;
    let mut chart = ChartBuilder::on(area)
        .caption(title, (FONT, 18))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..x1, 0.0..top)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("turnaround [us]")
        .y_desc("cycles")
        .label_style((FONT, 14))
        .axis_desc_style((FONT, 16))
        .draw()
        .map_err(|e| e.to_string())?;
    chart
        .draw_series(counts.iter().enumerate().map(|(i, &c)| {
            let x = i as f64 * bin_us;
            Rectangle::new([(x, 0.0), (x + bin_us, c as f64)], MEASURED.filled())
        }))
        .map_err(|e| e.to_string())?
        .label(format!(
            "cycles per {bin_us:.0} us ({off_scale} above {x1:.0} us)"
        ))
        .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], MEASURED.filled()));
    chart
        .draw_series(LineSeries::new(
            [(budget_us, 0.0), (budget_us, top)],
            LIMIT.stroke_width(2),
        ))
        .map_err(|e| e.to_string())?
        .label(format!("budget {budget_us:.0} us"))
        .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], LIMIT.stroke_width(2)));
    chart
        .configure_series_labels()
        .label_font((FONT, 14))
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(|e| e.to_string())
}
