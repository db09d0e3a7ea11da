//! `rsm-hil replay`: republish a recording's inputs to a live controller, or re-run a
//! controller in-process against them (`--rerun`).

use std::io::IsTerminal as _;
use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use rsm_config::Config;
use rsm_controller::build_controller;
use rsm_hil::loader::machine_data;
use rsm_hil::replay::republish::{Pacing, RepublishOptions, republish_with_progress};
use rsm_hil::replay::rerun::rerun_with_progress;
use rsm_hil::replay::{LoadedRecording, RerunReport, open_recording};
use rsm_ipc::{RunId, Stream};

/// Arguments of `rsm-hil replay`.
#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// The recording (MCAP) to replay.
    pub file: PathBuf,
    /// Re-run: feed the recorded measurements and setpoints through a controller built in
    /// this process and compare its actuations and states with the recorded ones. Exits
    /// non-zero at a difference unless --controller-config is given.
    #[arg(long)]
    pub rerun: bool,
    /// With --rerun: build the controller from this configuration instead of the one stored
    /// in the recording, and print the per-field differences (max and RMS).
    #[arg(long, requires = "rerun", value_name = "FILE")]
    pub controller_config: Option<PathBuf>,
    /// With --rerun: print the result as JSON.
    #[arg(long, requires = "rerun")]
    pub json: bool,
    /// Serve the recording over the Foxglove WebSocket protocol at ADDR:PORT (default
    /// 127.0.0.1:8765) instead of republishing it: the channels of `rsm-hil run --live`, in
    /// log-time order at --speed times the recorded pace, once a client subscribes.
    #[arg(long, value_name = "ADDR:PORT", num_args = 0..=1,
          default_missing_value = rsm_hil::hil::live::DEFAULT_LIVE_ADDRESS,
          conflicts_with_all = ["rerun", "as_fast_as_possible", "run_id", "record"])]
    pub live: Option<String>,
    /// Republish (or, with --live, serve) at this multiple of the recorded rate (2 = twice
    /// as fast). Default 1.
    #[arg(long, conflicts_with_all = ["rerun", "as_fast_as_possible"], value_name = "X")]
    pub speed: Option<f64>,
    /// Republish each sample as soon as the controller has answered the previous one.
    #[arg(long, conflicts_with = "rerun")]
    pub as_fast_as_possible: bool,
    /// Run id of the services to publish on (the live controller's --run-id); default: a
    /// new unique one, printed.
    #[arg(long, conflicts_with = "rerun", value_name = "ID")]
    pub run_id: Option<String>,
    /// Record what the controller answers (and the republished inputs) to this MCAP file.
    #[arg(long, conflicts_with = "rerun", value_name = "OUT")]
    pub record: Option<PathBuf>,
    /// Seconds to wait for the controller to connect, and then for each answer.
    #[arg(
        long,
        conflicts_with = "rerun",
        default_value_t = 10.0,
        value_name = "S"
    )]
    pub timeout_s: f64,
}

/// Runs `rsm-hil replay`.
pub fn run(args: ReplayArgs) -> anyhow::Result<()> {
    let loaded = open_recording(&args.file)?;
    for warning in &loaded.warnings {
        eprintln!("warning: {warning}");
    }
    if let Some(address) = &args.live {
        run_live(&args, &loaded, address)
    } else if args.rerun {
        run_rerun(&args, &loaded)
    } else {
        run_republish(&args, &loaded)
    }
}

fn run_rerun(args: &ReplayArgs, loaded: &LoadedRecording) -> anyhow::Result<()> {
    loaded.require(Stream::Measurement, "a re-run")?;
    loaded.require(Stream::Actuation, "a re-run")?;
    let config = match &args.controller_config {
        Some(path) => Config::load(path)?,
        None => loaded.stored_config()?,
    };
    let machine = machine_data(&config)?;
    let mut controller = build_controller(&config, &machine)
        .with_context(|| format!("cannot build the controller of {}", config.file().display()))?;
    // The status line: on a terminal only, never with --json (stdout stays the report).
    let bar = (!args.json && std::io::stdout().is_terminal()).then(|| count_bar(0, "cycles"));
    let report = rerun_with_progress(&loaded.recording, &mut controller, &mut |done, total| {
        if let Some(bar) = &bar {
            bar.set_length(total);
            bar.set_position(done);
        }
    });
    if let Some(bar) = &bar {
        bar.finish_and_clear();
    }
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&report.to_json(&loaded.warnings))?
        );
    } else {
        print_report(args, &report);
    }
    if report.cycles == 0 {
        anyhow::bail!(
            "recording {}: no measurement has a recorded actuation; nothing was compared",
            loaded.path.display()
        );
    }
    if let Some(d) = report.first_divergence
        && args.controller_config.is_none()
    {
        anyhow::bail!(
            "re-run of {} diverges from the recording at cycle {}: {} recorded {:e}, re-run {:e}",
            loaded.path.display(),
            d.cycle,
            d.field,
            d.recorded,
            d.rerun
        );
    }
    Ok(())
}

fn print_report(args: &ReplayArgs, report: &RerunReport) {
    let config = args.controller_config.as_ref().map_or(
        "the configuration stored in the recording".to_owned(),
        |p| p.display().to_string(),
    );
    println!("re-run of {} with {config}", args.file.display());
    println!("cycles compared:          {}", report.cycles);
    println!(
        "unanswered measurements:  {}",
        report.unanswered_measurements
    );
    println!("missing setpoints:        {}", report.missing_setpoints);
    println!("missing states:           {}", report.missing_states);
    if report.identical {
        println!("identical:                yes (every compared number has the recorded bits)");
        return;
    }
    println!("identical:                no");
    if let Some(d) = report.first_divergence {
        println!(
            "first divergence:         cycle {}, {}: recorded {:e}, re-run {:e}",
            d.cycle, d.field, d.recorded, d.rerun
        );
    }
    println!();
    println!(
        "{:<28} {:>14} {:>14} {:>10}",
        "field", "max |diff|", "RMS diff", "cycles"
    );
    for (name, diff) in &report.diffs {
        if diff.differing_cycles > 0 {
            println!(
                "{name:<28} {:>14.6e} {:>14.6e} {:>10}",
                diff.max_abs, diff.rms, diff.differing_cycles
            );
        }
    }
}

fn run_republish(args: &ReplayArgs, loaded: &LoadedRecording) -> anyhow::Result<()> {
    let pacing = match (args.speed, args.as_fast_as_possible) {
        (Some(speed), _) => Pacing::Speed(speed),
        (None, true) => Pacing::AsFastAsPossible,
        (None, false) => Pacing::Speed(1.0),
    };
    let run_id = match &args.run_id {
        Some(id) => RunId::new(id).with_context(|| format!("--run-id {id}"))?,
        None => RunId::unique(),
    };
    eprintln!("republishing on run id {run_id}");
    let options = RepublishOptions::new(pacing, run_id, args.record.clone(), args.timeout_s)?;
    let bar = std::io::stdout()
        .is_terminal()
        .then(|| count_bar(0, "measurements"));
    let result = republish_with_progress(loaded, &options, &mut |p| {
        if let Some(bar) = &bar {
            bar.set_length(p.total);
            bar.set_position(p.published);
            bar.set_message(format!("{} answered", p.answered));
        }
    });
    if let Some(bar) = &bar {
        bar.finish_and_clear();
    }
    let summary = result?;
    println!("{summary}");
    if summary.interrupted {
        anyhow::bail!(
            "the republish was stopped by a signal after {} measurements",
            summary.published
        );
    }
    Ok(())
}

/// The status line of a replay: elapsed, `pos/len UNIT`, the remaining time and a message;
/// on stdout, which the caller has checked is a terminal; cleared before the result.
fn count_bar(len: u64, unit: &str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::with_draw_target(
        Some(len),
        indicatif::ProgressDrawTarget::stdout_with_hz(5),
    );
    if let Ok(style) = indicatif::ProgressStyle::with_template(&format!(
        "{{elapsed_precise}} [{{bar:24}}] {{pos}}/{{len}} {unit}, {{eta}} left {{msg}}"
    )) {
        bar.set_style(style.progress_chars("=> "));
    }
    bar
}

/// `rsm-hil replay FILE --live`: the recording over the Foxglove WebSocket protocol, with a
/// status line on a terminal.
fn run_live(args: &ReplayArgs, loaded: &LoadedRecording, address: &str) -> anyhow::Result<()> {
    use rsm_hil::hil::live::{LiveServer, app_url, message_count, serve_recording};
    let address: std::net::SocketAddr = address
        .parse()
        .with_context(|| format!("--live {address}: expected ADDR:PORT, e.g. 127.0.0.1:8765"))?;
    let speed = args.speed.unwrap_or(1.0);
    if !(speed.is_finite() && speed > 0.0) {
        anyhow::bail!("--speed {speed}: must be a positive number");
    }
    let mut live = LiveServer::start(address, 1)?;
    eprintln!(
        "live view: ws://{}  open {}  (waiting for a client)",
        live.address(),
        app_url(live.address())
    );
    let total = message_count(&loaded.recording);
    let bar = std::io::stdout()
        .is_terminal()
        .then(|| count_bar(total, "messages"));
    let mut on_progress = |sent: u64| {
        if let Some(bar) = &bar {
            bar.set_position(sent);
        }
    };
    serve_recording(
        &mut live,
        &loaded.recording,
        speed,
        true,
        &|| false,
        &mut on_progress,
    );
    if let Some(bar) = &bar {
        bar.finish_and_clear();
    }
    let report = live.stop();
    eprintln!(
        "live view: {} of {} messages of {} sent",
        report.messages_encoded,
        total,
        loaded.path.display()
    );
    Ok(())
}
