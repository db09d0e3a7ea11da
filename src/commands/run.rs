//! `rsm-hil run`: the HIL process set ([`rsm_hil::hil::launcher`]): plant, controller and
//! recorder as separate processes over iceoryx2, a summary of the deadline monitor and the
//! tracking, and the recording.

use std::io::IsTerminal as _;
use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::{Args, ValueEnum};
use rsm_config::{Config, ConfigError, RunMode};
use rsm_hil::hil::bridge::WireReport;
use rsm_hil::hil::launcher::{
    LaunchOptions, LiveOptions, PlantSide, RunOutcome, launch_observed, sibling_bin_dir,
};
use rsm_hil::hil::recorder::{RecorderSummary, RunProgress};
use rsm_hil::simulation::{controller_name, cycle_count};
use serde::Serialize;

use super::selection::RunSelection;

/// How the plant paces the run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ModeArg {
    /// Absolute periodic wake-ups at the rate (CLOCK_MONOTONIC).
    Realtime,
    /// The plant waits for each actuation: deterministic, as fast as possible.
    Lockstep,
}

/// What stands on the plant side of the run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum PlantArg {
    /// The plant emulator process on iceoryx2.
    Emulator,
    /// The UDP bridge to an I/O board (`--endpoint`), or to a local `io-endpoint`.
    Bridge,
}

/// Arguments of `rsm-hil run`.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// Configuration, scenario, controller.
    #[command(flatten)]
    pub selection: RunSelection,
    /// Pacing (default: the configuration's `run.mode`).
    #[arg(long, value_enum)]
    pub mode: Option<ModeArg>,
    /// Control and PWM rate in Hz (default: `run.rate_hz`). The turnaround budget and the
    /// sleep-then-spin margin are capped at one period and half a period, and the plant's
    /// internal step becomes the largest one not above `plant.internal_step_s` that divides
    /// the period.
    #[arg(long, value_name = "HZ")]
    pub rate_hz: Option<f64>,
    /// Duration in s (default: the scenario's).
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    /// The MCAP file to write (default: a timestamped file in `recording.directory`, or none
    /// with `recording.enabled = false`).
    #[arg(long, value_name = "FILE")]
    pub record: Option<PathBuf>,
    /// The plant side: the emulator, or the bridge to an I/O board over UDP (wire protocol
    /// v1, docs/wire-protocol.md).
    #[arg(long, value_enum, default_value = "emulator")]
    pub plant: PlantArg,
    /// The board's (or a remote `rsm-hil io-endpoint`'s) address HOST:PORT, with `--plant
    /// bridge`; without it the launcher starts a local `io-endpoint` on loopback.
    #[arg(long, value_name = "HOST:PORT", requires = "plant")]
    pub endpoint: Option<String>,
    /// Print the summary as JSON: {"run_id", "mode", "controller", "scenario", "rate_hz",
    /// "cycles", "deadline_misses", "fallback_periods", "overruns", "recorder_holds" (lockstep
    /// cycles before which the plant waited for the recorder), "safe_state",
    /// "turnaround_us": {"p50", "p99", "p999", "max"}, "transport_in_us", "ekf_us",
    /// "feedback_us", "transport_out_us" (each as turnaround_us),
    /// "turnaround_histogram_25us", "rms_current_error_a", "samples" (per stream),
    /// "lost_samples", "unanswered_measurements", "wire_skipped_periods", "wire_in_us",
    /// "wire_out_us" (the recorder's, as turnaround_us; every key of the recorder's
    /// summary is there under its own name), "recording",
    /// "recording_bytes", "wall_s" (from the plant's start), "loop_s" (the plant's loop), "stop_ms",
    /// "failure", "interrupted", "plant" ("emulator" or "bridge"), "wire" (bridge runs, else
    /// null: {"endpoint", "session_id", "meas_received", "frames_lost", "frames_duplicated",
    /// "frames_reordered", "frames_bad_crc", "frames_malformed", "frames_wrong_session",
    /// "acts_sent", "acts_not_sent", "acts_late", "acts_missing", "periods_held",
    /// "periods_zeroed", "wire_in_us", "wire_out_us", "turnaround_us" (each as
    /// turnaround_us), "wire_share_p50"})}.
    #[arg(long)]
    pub json: bool,
    /// Serve every stream live over the Foxglove WebSocket protocol at ADDR:PORT (default
    /// 127.0.0.1:8765; port 0 takes a free one): the `live` process, with the recording's
    /// topics, schemas and CDR bytes. The address to open in Foxglove is printed on stderr.
    #[arg(long, value_name = "ADDR:PORT", num_args = 0..=1,
          default_missing_value = rsm_hil::hil::live::DEFAULT_LIVE_ADDRESS)]
    pub live: Option<String>,
    /// With --live: send every N-th sample (by seq) of the streams (all by default).
    #[arg(long, value_name = "N", requires = "live", default_value_t = 1,
          value_parser = clap::value_parser!(u64).range(1..))]
    pub live_decimate: u64,
    /// With --live: start the run only once a viewer subscribes to a channel, so that there
    /// is time to open it (the default when stdout is a terminal and without --json).
    #[arg(long, requires = "live", conflicts_with = "live_no_wait")]
    pub live_wait: bool,
    /// With --live: start the run at once, with or without a viewer (the default when
    /// stdout is not a terminal, or with --json).
    #[arg(long, requires = "live")]
    pub live_no_wait: bool,
    /// Run id: part of every service name of the run (default: a fresh one). A run id in
    /// use (another run's, or processes on its services) is refused, exit code 2.
    #[arg(long, value_name = "ID")]
    pub run_id: Option<String>,
}

/// The configuration of `args` with its overrides applied and checked.
fn resolve_config(args: &RunArgs) -> anyhow::Result<Config> {
    let mut config = args.selection.load_config()?;
    if let Some(mode) = args.mode {
        config.run.mode = match mode {
            ModeArg::Realtime => RunMode::Realtime,
            ModeArg::Lockstep => RunMode::Lockstep,
        };
    }
    if let Some(rate_hz) = args.rate_hz {
        config.set_rate_hz(rate_hz);
    }
    let problems = config.problems();
    if !problems.is_empty() {
        return Err(ConfigError::Invalid {
            path: args.selection.config.clone(),
            problems,
        }
        .into());
    }
    Ok(config)
}

/// `YYYYMMDDTHHMMSSZ` of the current UTC time (days to civil date: H. Hinnant's algorithm).
fn utc_timestamp() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1_460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}{month:02}{day:02}T{:02}{:02}{:02}Z",
        rem / 3_600,
        rem % 3_600 / 60,
        rem % 60
    )
}

/// Runs `rsm-hil run`.
pub fn run(args: RunArgs) -> anyhow::Result<()> {
    let config = resolve_config(&args)?;
    let scenario = config.load_scenario()?;
    let period_s = config.run.period_s();
    let cycles = match args.duration {
        Some(d) if d.is_finite() && d > 0.0 => Some((d / period_s).ceil() as u64),
        Some(d) => bail!("--duration {d}: must be a positive number of seconds"),
        None => None,
    };
    let cycles_planned = cycles.unwrap_or(cycle_count(&scenario, period_s) as u64);
    let mode = match config.run.mode {
        RunMode::Realtime => "realtime",
        RunMode::Lockstep => "lockstep",
    };
    let controller = controller_name(config.controller.kind);
    let recording = match &args.record {
        Some(path) => Some(path.clone()),
        None if config.recording.enabled => Some(config.recording.directory.join(format!(
            "{}-{}-{controller}-{mode}.mcap",
            utc_timestamp(),
            scenario.name
        ))),
        None => None,
    };
    if let Some(dir) = recording.as_ref().and_then(|p| p.parent())
        && !dir.as_os_str().is_empty()
    {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create the recording directory {}", dir.display()))?;
    }
    let options = LaunchOptions {
        config: config.clone(),
        cycles,
        recording,
        bin_dir: sibling_bin_dir().context("cannot locate the rsm-hil executable")?,
        run_id: args
            .run_id
            .as_deref()
            .map(rsm_ipc::RunId::new)
            .transpose()
            .context("--run-id")?,
        plant_side: match args.plant {
            PlantArg::Emulator => {
                if args.endpoint.is_some() {
                    bail!("--endpoint needs --plant bridge");
                }
                PlantSide::Emulator
            }
            PlantArg::Bridge => PlantSide::Bridge {
                endpoint: args.endpoint.clone(),
            },
        },
        live: match &args.live {
            Some(address) => {
                address.parse::<std::net::SocketAddr>().with_context(|| {
                    format!("--live {address}: expected ADDR:PORT, e.g. 127.0.0.1:8765")
                })?;
                Some(LiveOptions {
                    address: address.clone(),
                    decimate: args.live_decimate,
                    wait_for_viewer: args.live_wait
                        || (!args.live_no_wait && !args.json && std::io::stdout().is_terminal()),
                })
            }
            None => None,
        },
    };
    if !args.json {
        eprintln!(
            "run: {mode}, controller {controller}, scenario {}, {} Hz, {cycles_planned} cycles",
            scenario.name, config.run.rate_hz
        );
    }
    // The status line: on a terminal only, never with --json (stdout stays the summary).
    let outcome = if !args.json && std::io::stdout().is_terminal() {
        let bar = cycles_bar(cycles_planned);
        let mut on_progress = |p: &RunProgress| {
            bar.set_position(p.cycles.min(cycles_planned));
            bar.set_message(run_message(p));
        };
        let outcome = launch_observed(&options, Some(&mut on_progress));
        bar.finish_and_clear();
        outcome?
    } else {
        launch_observed(&options, None)?
    };
    if let Some(f) = &outcome.viewer_failure {
        eprintln!(
            "warning: the {} process (pid {}) ended: {}; the run went on without it",
            f.process, f.pid, f.status
        );
    }
    let header = Header {
        mode,
        plant: match args.plant {
            PlantArg::Emulator => "emulator",
            PlantArg::Bridge => "bridge",
        },
        controller,
        scenario: &scenario.name,
        rate_hz: config.run.rate_hz,
    };
    if args.json {
        println!("{}", summary_json(&header, &outcome)?);
    } else {
        print!("{}", summary_table(&header, &outcome));
    }
    if let Some(f) = &outcome.failure {
        bail!(
            "the {} process (pid {}) ended the run: {}{}{}",
            f.process,
            f.pid,
            f.status,
            outcome
                .other_failures
                .iter()
                .map(|o| format!("; then {} {}", o.process, o.status))
                .collect::<String>(),
            if outcome.summary.is_none() {
                "; the recorder did not report a summary (the recorder's figures above are empty)"
            } else {
                ""
            }
        );
    }
    if outcome.summary.is_none() {
        bail!("the recorder did not report a summary");
    }
    Ok(())
}

/// The terminal status line of a run: elapsed, the cycles done of those planned, the
/// remaining time (from the rate so far), and the message of [`run_message`]. Drawn on
/// stdout, which the caller has checked is a terminal; cleared before the summary.
pub(crate) fn cycles_bar(len: u64) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::with_draw_target(
        Some(len),
        indicatif::ProgressDrawTarget::stdout_with_hz(5),
    );
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "{elapsed_precise} [{bar:24}] {pos}/{len} cycles, {eta} left | {msg}",
    ) {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.enable_steady_tick(std::time::Duration::from_millis(200));
    bar
}

/// `deadline misses N, turnaround p99 X us`.
pub(crate) fn run_message(p: &RunProgress) -> String {
    format!(
        "deadline misses {}, turnaround p99 {:.1} us",
        p.deadline_misses, p.turnaround_p99_us
    )
}

/// The run's identity in the summary.
#[derive(Serialize)]
struct Header<'a> {
    mode: &'static str,
    plant: &'static str,
    controller: &'static str,
    scenario: &'a str,
    rate_hz: f64,
}

/// The `--json` summary: the header, the recorder's [`RecorderSummary`] (every field, by
/// its serde names) and the launcher's outcome.
#[derive(Serialize)]
struct SummaryJson<'a> {
    run_id: String,
    #[serde(flatten)]
    header: &'a Header<'a>,
    #[serde(flatten)]
    summary: &'a RecorderSummary,
    overruns: Option<u64>,
    recorder_holds: Option<u64>,
    recording: Option<String>,
    recording_bytes: Option<u64>,
    wall_s: f64,
    loop_s: Option<f64>,
    stop_ms: Option<f64>,
    failure: Option<String>,
    interrupted: bool,
    wire: Option<WireJson<'a>>,
}

/// The wire's counters ([`WireReport`], by its serde names) and its share of the
/// turnaround (bridge runs).
#[derive(Serialize)]
struct WireJson<'a> {
    #[serde(flatten)]
    report: &'a WireReport,
    wire_share_p50: f64,
}

fn summary_json(h: &Header, o: &RunOutcome) -> anyhow::Result<String> {
    let s = o.summary.clone().unwrap_or_default();
    let wire = o.plant.as_ref().and_then(|p| p.wire.as_ref());
    let json = SummaryJson {
        run_id: o.run_id.to_string(),
        header: h,
        summary: &s,
        overruns: o.plant.map(|p| p.overruns),
        recorder_holds: o.plant.map(|p| p.recorder_holds),
        recording: o.recording.as_ref().map(|p| p.display().to_string()),
        recording_bytes: o.recording_bytes,
        wall_s: o.wall_s,
        loop_s: o.plant.map(|p| p.loop_s),
        stop_ms: o.stop_ms,
        failure: o
            .failure
            .as_ref()
            .map(|f| format!("{} (pid {}): {}", f.process, f.pid, f.status)),
        interrupted: o.interrupted,
        wire: wire.map(|w| WireJson {
            report: w,
            wire_share_p50: if s.turnaround_us.p50 > 0.0 {
                (w.wire_in_us.p50 + w.wire_out_us.p50) / s.turnaround_us.p50
            } else {
                0.0
            },
        }),
    };
    serde_json::to_string(&json).context("cannot serialise the summary")
}

fn summary_table(h: &Header, o: &RunOutcome) -> String {
    use std::fmt::Write as _;
    let mut t = String::new();
    let s = o.summary.clone().unwrap_or_default();
    let loop_s = o.plant.map_or(o.wall_s, |p| p.loop_s);
    // Writing to a String cannot fail.
    let _ = writeln!(
        t,
        "run {}: {}{}, controller {}, scenario {}, {} Hz{}",
        o.run_id,
        h.mode,
        if h.plant == "bridge" { ", bridge" } else { "" },
        h.controller,
        h.scenario,
        h.rate_hz,
        if o.interrupted { " (interrupted)" } else { "" }
    );
    let per_100k = if s.cycles == 0 {
        0.0
    } else {
        s.deadline_misses as f64 * 1e5 / s.cycles as f64
    };
    let _ = writeln!(
        t,
        "cycles {} in {:.3} s ({:.2}x real time); deadline misses {} ({per_100k:.1} per 100k), \
         fallback periods {}, plant overruns {}{}",
        s.cycles,
        loop_s,
        if loop_s > 0.0 {
            s.cycles as f64 / h.rate_hz / loop_s
        } else {
            0.0
        },
        s.deadline_misses,
        s.fallback_periods,
        o.plant
            .map_or_else(|| "-".to_owned(), |p| p.overruns.to_string()),
        match s.safe_state_seq {
            Some(seq) => format!("; SAFE STATE after cycle {seq}"),
            None => String::new(),
        }
    );
    let _ = writeln!(
        t,
        "{:<16} {:>9} {:>9} {:>9} {:>9}",
        "us", "p50", "p99", "p99.9", "max"
    );
    for (name, p) in [
        ("turnaround", &s.turnaround_us),
        ("  transport in", &s.transport_in_us),
        ("  EKF", &s.ekf_us),
        ("  feedback", &s.feedback_us),
        ("  transport out", &s.transport_out_us),
    ] {
        let _ = writeln!(
            t,
            "{name:<16} {:>9.2} {:>9.2} {:>9.2} {:>9.2}",
            p.p50, p.p99, p.p999, p.max
        );
    }
    if let Some(w) = o.plant.and_then(|p| p.wire) {
        let _ = writeln!(
            t,
            "{:<16} {:>9.2} {:>9.2} {:>9.2} {:>9.2}",
            "  wire in (est.)",
            w.wire_in_us.p50,
            w.wire_in_us.p99,
            w.wire_in_us.p999,
            w.wire_in_us.max
        );
        let _ = writeln!(
            t,
            "{:<16} {:>9.2} {:>9.2} {:>9.2} {:>9.2}",
            "  wire out (est.)",
            w.wire_out_us.p50,
            w.wire_out_us.p99,
            w.wire_out_us.p999,
            w.wire_out_us.max
        );
        let _ = writeln!(
            t,
            "wire to {}: MEAS {} received, lost {}, duplicated {}, reordered {}, bad CRC {}, \
             malformed {}, wrong session {}; ACT sent {}, not sent {}, late at the board {}, \
             missing {}; periods held {}, zeroed {}",
            w.endpoint.map_or_else(|| "-".to_owned(), |e| e.to_string()),
            w.meas_received,
            w.frames_lost,
            w.frames_duplicated,
            w.frames_reordered,
            w.frames_bad_crc,
            w.frames_malformed,
            w.frames_wrong_session,
            w.acts_sent,
            w.acts_not_sent,
            w.acts_late,
            w.acts_missing,
            w.periods_held,
            w.periods_zeroed
        );
    }
    let _ = writeln!(
        t,
        "turnaround histogram (25 us bins, last >= 500 us): {:?}",
        s.turnaround_histogram_25us
    );
    let _ = writeln!(
        t,
        "tracking: rms |i_ref - i| {:.4} A; measurements the controller skipped {}; \
         samples lost by the recorder {}",
        s.rms_current_error_a, s.unanswered_measurements, s.lost_samples
    );
    match (&o.recording, o.recording_bytes) {
        (Some(path), Some(bytes)) => {
            let _ = writeln!(
                t,
                "recording: {} ({:.1} kB)",
                path.display(),
                bytes as f64 / 1e3
            );
        }
        (Some(path), None) => {
            let _ = writeln!(t, "recording: {} (missing)", path.display());
        }
        (None, _) => {
            let _ = writeln!(t, "recording: none");
        }
    }
    t
}
