//! The `rsm-hil impair` command: arguments, signal handling, stats on stdout.

use std::io::Write;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use crate::ImpairError;
use crate::relay::{Relay, RelayConfig};
use crate::settings::{DirectionFilter, ImpairSettings, Impairment};
use crate::stats::Stats;

/// `rsm-hil impair`: a UDP relay with seeded drop, duplicate, reorder, delay and corrupt
/// probabilities, between a host (which sends to `--listen`) and a board (`--forward`).
#[derive(Debug, Clone, PartialEq, clap::Parser)]
#[command(name = "impair")]
pub struct ImpairArgs {
    /// Address to listen on (the host/bridge sends here).
    #[arg(long, value_name = "ADDR")]
    pub listen: SocketAddr,
    /// Address of the board/endpoint to forward to.
    #[arg(long, value_name = "ADDR")]
    pub forward: SocketAddr,
    /// Drop probability per datagram.
    #[arg(
        long,
        value_name = "P",
        default_value_t = 0.0,
        allow_negative_numbers = true
    )]
    pub drop: f64,
    /// Duplicate probability per datagram.
    #[arg(
        long,
        value_name = "P",
        default_value_t = 0.0,
        allow_negative_numbers = true
    )]
    pub duplicate: f64,
    /// Reorder probability (hold a datagram and send it after the next one).
    #[arg(
        long,
        value_name = "P",
        default_value_t = 0.0,
        allow_negative_numbers = true
    )]
    pub reorder: f64,
    /// Delay probability per datagram.
    #[arg(
        long,
        value_name = "P",
        default_value_t = 0.0,
        allow_negative_numbers = true
    )]
    pub delay: f64,
    /// Fixed delay of a delayed datagram (ns).
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub delay_ns: u64,
    /// Largest uniform random extra delay (ns).
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub jitter_ns: u64,
    /// Probability of flipping one random bit of one random byte.
    #[arg(
        long,
        value_name = "P",
        default_value_t = 0.0,
        allow_negative_numbers = true
    )]
    pub corrupt: f64,
    /// Seed of the decisions [default: 0, or the settings file's].
    #[arg(long, value_name = "S")]
    pub seed: Option<u64>,
    /// Directions the impairments apply to.
    #[arg(long, value_enum, default_value_t = DirectionFilter::Both)]
    pub direction: DirectionFilter,
    /// Stop after this many seconds (default: on SIGINT/SIGTERM only).
    #[arg(long, value_name = "S", allow_negative_numbers = true)]
    pub duration_s: Option<f64>,
    /// Also write the final stats JSON to this file.
    #[arg(long, value_name = "FILE")]
    pub stats: Option<PathBuf>,
    /// TOML impairment settings (seed, [to_board], [to_host], queue_capacity,
    /// hold_timeout_ns), in place of the per-impairment flags.
    #[arg(
        long,
        value_name = "FILE",
        conflicts_with_all = ["drop", "duplicate", "reorder", "delay", "delay_ns", "jitter_ns", "corrupt", "direction"]
    )]
    pub settings: Option<PathBuf>,
    /// Delay-queue slots (datagrams) [default: 1024, or the settings file's].
    #[arg(long, value_name = "N")]
    pub queue_capacity: Option<usize>,
    /// Hold timeout of a reordered datagram (ns, 0: none) [default: 50 ms, or the
    /// settings file's].
    #[arg(long, value_name = "N")]
    pub hold_timeout_ns: Option<u64>,
    /// Write the per-datagram event log here (JSON lines).
    #[arg(long, value_name = "FILE")]
    pub events: Option<PathBuf>,
    /// Events kept in memory for `--events` (preallocated).
    #[arg(long, value_name = "N", default_value_t = 1_000_000)]
    pub events_max: usize,
}

/// `delay_ns` -> `--delay-ns`.
fn flag_name(field: &str) -> String {
    format!("--{}", field.replace('_', "-"))
}

impl ImpairArgs {
    /// The relay configuration these arguments describe, validated; errors name the flag
    /// (or the settings-file field).
    pub fn to_config(&self) -> Result<RelayConfig, ImpairError> {
        let mut settings = match &self.settings {
            Some(path) => {
                let text = std::fs::read_to_string(path).map_err(|source| ImpairError::File {
                    path: path.clone(),
                    source,
                })?;
                ImpairSettings::from_toml(&text)?
            }
            None => {
                let impairment = Impairment {
                    drop: self.drop,
                    duplicate: self.duplicate,
                    reorder: self.reorder,
                    delay: self.delay,
                    delay_ns: self.delay_ns,
                    jitter_ns: self.jitter_ns,
                    corrupt: self.corrupt,
                };
                impairment.validate("").map_err(|e| match e {
                    ImpairError::InvalidSetting { field, reason } => ImpairError::InvalidSetting {
                        field: flag_name(&field),
                        reason,
                    },
                    other => other,
                })?;
                ImpairSettings::uniform(0, impairment, self.direction)
            }
        };
        if let Some(seed) = self.seed {
            settings.seed = seed;
        }
        if let Some(n) = self.queue_capacity {
            settings.queue_capacity = n;
        }
        if let Some(ns) = self.hold_timeout_ns {
            settings.hold_timeout_ns = ns;
        }
        settings.validate().map_err(|e| match e {
            ImpairError::InvalidSetting { field, reason }
                if field == "queue_capacity" || field == "hold_timeout_ns" =>
            {
                ImpairError::InvalidSetting {
                    field: flag_name(&field),
                    reason,
                }
            }
            other => other,
        })?;
        let max_duration = match self.duration_s {
            None => None,
            Some(s) if s.is_finite() && s > 0.0 && s < 1e9 => Some(Duration::from_secs_f64(s)),
            Some(s) => {
                return Err(ImpairError::InvalidSetting {
                    field: "--duration-s".to_string(),
                    reason: format!("must be finite and positive, got {s}"),
                });
            }
        };
        Ok(RelayConfig {
            listen: self.listen,
            forward: self.forward,
            settings,
            max_duration,
            event_log_capacity: if self.events.is_some() {
                self.events_max
            } else {
                0
            },
        })
    }
}

static STOP_SIGNALLED: AtomicBool = AtomicBool::new(false);

extern "C" fn on_stop_signal(_signal: libc::c_int) {
    // Async-signal-safe: one atomic store.
    STOP_SIGNALLED.store(true, Ordering::SeqCst);
}

/// Installs the stop handler for SIGINT and SIGTERM; returns the previous actions.
fn install_handlers() -> Result<[libc::sigaction; 2], ImpairError> {
    let mut previous = [const { None }; 2];
    for (slot, signal) in previous.iter_mut().zip([libc::SIGINT, libc::SIGTERM]) {
        // SAFETY: a zeroed sigaction is a valid "no flags, empty mask" value; the handler
        // only does an atomic store, which is async-signal-safe; `old` is a live out
        // parameter.
        let (rc, old) = unsafe {
            let mut action: libc::sigaction = std::mem::zeroed();
            action.sa_sigaction = on_stop_signal as extern "C" fn(libc::c_int) as usize;
            action.sa_flags = libc::SA_RESTART;
            libc::sigemptyset(&raw mut action.sa_mask);
            let mut old: libc::sigaction = std::mem::zeroed();
            let rc = libc::sigaction(signal, &raw const action, &raw mut old);
            (rc, old)
        };
        if rc != 0 {
            return Err(std::io::Error::last_os_error().into());
        }
        *slot = Some(old);
    }
    match previous {
        [Some(a), Some(b)] => Ok([a, b]),
        _ => Err(std::io::Error::other("signal handlers not installed").into()),
    }
}

/// Puts back the actions [`install_handlers`] replaced.
fn restore_handlers(previous: &[libc::sigaction; 2]) {
    for (old, signal) in previous.iter().zip([libc::SIGINT, libc::SIGTERM]) {
        // SAFETY: `old` is an action the kernel handed back for this signal.
        unsafe {
            libc::sigaction(signal, old, std::ptr::null_mut());
        }
    }
}

/// Installs SIGINT and SIGTERM handlers that set (and returns) the process-wide stop flag
/// that [`run_cli`] watches. Idempotent; [`run_cli`] installs them itself (and puts the
/// previous ones back when it returns).
pub fn install_stop_signals() -> Result<&'static AtomicBool, ImpairError> {
    install_handlers()?;
    Ok(&STOP_SIGNALLED)
}

fn write_file(path: &PathBuf, text: &str) -> Result<(), ImpairError> {
    std::fs::write(path, text).map_err(|source| ImpairError::File {
        path: path.clone(),
        source,
    })
}

/// Runs the relay the arguments describe until SIGINT/SIGTERM or `--duration-s`, then
/// prints the stats JSON on stdout (and writes `--stats` and `--events`).
pub fn run_cli(args: ImpairArgs) -> Result<Stats, ImpairError> {
    let config = args.to_config()?;
    STOP_SIGNALLED.store(false, Ordering::SeqCst);
    let previous = install_handlers()?;
    let result = relay_until_stopped(&args, config);
    restore_handlers(&previous);
    result
}

fn relay_until_stopped(args: &ImpairArgs, config: RelayConfig) -> Result<Stats, ImpairError> {
    let signalled = &STOP_SIGNALLED;
    let relay = Relay::bind(config.clone())?;
    eprintln!(
        "rsm-impair: relaying {} -> {} (seed {})",
        relay.listen_addr()?,
        config.forward,
        config.settings.seed
    );
    let handle = relay.spawn()?;
    while !handle.is_finished() {
        if signalled.load(Ordering::SeqCst) {
            handle.stop();
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let outcome = handle.join()?;
    let json = outcome.stats.to_json();
    if let Some(path) = &args.stats {
        write_file(path, &json)?;
    }
    if let Some(path) = &args.events {
        let mut text = String::with_capacity(outcome.events.len() * 160);
        for event in &outcome.events {
            let line = serde_json::to_string(event)
                .map_err(|e| ImpairError::Io(std::io::Error::other(e)))?;
            text.push_str(&line);
            text.push('\n');
        }
        write_file(path, &text)?;
    }
    let mut out = std::io::stdout().lock();
    writeln!(out, "{json}")?;
    out.flush()?;
    Ok(outcome.stats)
}
