//! Impairment settings: what to inject, per direction, and their validation.

use serde::{Deserialize, Serialize};

use crate::ImpairError;

/// Largest accepted fixed delay plus jitter, and hold timeout: 60 s.
pub const MAX_DELAY_NS: u64 = 60_000_000_000;

/// Largest accepted delay-queue capacity (datagrams).
pub const MAX_QUEUE_CAPACITY: usize = 65_536;

/// Default delay-queue capacity (datagrams, shared by both directions): 1024 slots of
/// [`crate::MAX_DATAGRAM`] bytes, 2 MiB.
pub const DEFAULT_QUEUE_CAPACITY: usize = 1024;

/// Default hold timeout of a reordered datagram: 50 ms.
pub const DEFAULT_HOLD_TIMEOUT_NS: u64 = 50_000_000;

/// A direction through the relay.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Direction {
    /// Host (bridge) -> board: datagrams arriving on the listen address, sent to `forward`.
    ToBoard,
    /// Board -> host: datagrams arriving from `forward`, sent to the last listen-side peer.
    ToHost,
}

impl Direction {
    /// Both directions, in the order of the stats.
    pub const ALL: [Direction; 2] = [Direction::ToBoard, Direction::ToHost];

    /// The ChaCha stream of this direction's decisions.
    pub fn stream(self) -> u64 {
        match self {
            Direction::ToBoard => 0,
            Direction::ToHost => 1,
        }
    }

    /// 0 for [`Direction::ToBoard`], 1 for [`Direction::ToHost`].
    pub fn as_index(self) -> usize {
        match self {
            Direction::ToBoard => 0,
            Direction::ToHost => 1,
        }
    }
}

/// Which directions a single [`Impairment`] applies to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum DirectionFilter {
    /// Host -> board and board -> host, each with its own decision stream.
    #[default]
    Both,
    /// Host -> board only.
    ToBoard,
    /// Board -> host only.
    ToHost,
}

impl DirectionFilter {
    /// Whether `direction` passes the filter.
    pub fn includes(self, direction: Direction) -> bool {
        match self {
            DirectionFilter::Both => true,
            DirectionFilter::ToBoard => direction == Direction::ToBoard,
            DirectionFilter::ToHost => direction == Direction::ToHost,
        }
    }
}

/// The impairments of one direction. Every probability is per datagram, in [0, 1].
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Impairment {
    /// Probability that a datagram is dropped (then nothing else applies to it).
    pub drop: f64,
    /// Probability that a datagram is sent twice (the copy right after the original).
    pub duplicate: f64,
    /// Probability that a datagram is held back and sent right after the next datagram of
    /// its direction. Not applied to a datagram whose predecessor was held (that one is
    /// released by it), so at most one datagram is held per direction.
    pub reorder: f64,
    /// Probability that a datagram is delayed by `delay_ns` plus a uniform extra in
    /// `[0, jitter_ns]`. Not applied to a held (reordered) datagram.
    pub delay: f64,
    /// Fixed part of the delay (ns).
    pub delay_ns: u64,
    /// Largest random extra delay (ns), drawn uniformly in `[0, jitter_ns]`.
    pub jitter_ns: u64,
    /// Probability that one random bit of one random byte is flipped (not applied to an
    /// empty datagram).
    pub corrupt: f64,
}

impl Impairment {
    /// No impairment: every datagram is forwarded untouched.
    pub const NONE: Impairment = Impairment {
        drop: 0.0,
        duplicate: 0.0,
        reorder: 0.0,
        delay: 0.0,
        delay_ns: 0,
        jitter_ns: 0,
        corrupt: 0.0,
    };

    /// Checks the probabilities (finite, in [0, 1]) and the delays (fixed plus jitter at
    /// most [`MAX_DELAY_NS`]); the error names the field as `prefix.field`.
    pub fn validate(&self, prefix: &str) -> Result<(), ImpairError> {
        let probabilities = [
            ("drop", self.drop),
            ("duplicate", self.duplicate),
            ("reorder", self.reorder),
            ("delay", self.delay),
            ("corrupt", self.corrupt),
        ];
        for (name, p) in probabilities {
            if !p.is_finite() || !(0.0..=1.0).contains(&p) {
                return Err(ImpairError::InvalidSetting {
                    field: field_name(prefix, name),
                    reason: format!("a probability must be in [0, 1], got {p}"),
                });
            }
        }
        if self.delay_ns > MAX_DELAY_NS {
            return Err(ImpairError::InvalidSetting {
                field: field_name(prefix, "delay_ns"),
                reason: format!("at most {MAX_DELAY_NS} ns, got {}", self.delay_ns),
            });
        }
        if self.jitter_ns > MAX_DELAY_NS - self.delay_ns {
            return Err(ImpairError::InvalidSetting {
                field: field_name(prefix, "jitter_ns"),
                reason: format!(
                    "delay_ns + jitter_ns must be at most {MAX_DELAY_NS} ns, got {} + {}",
                    self.delay_ns, self.jitter_ns
                ),
            });
        }
        Ok(())
    }
}

fn field_name(prefix: &str, name: &str) -> String {
    if prefix.is_empty() {
        name.to_string()
    } else {
        format!("{prefix}.{name}")
    }
}

/// Everything the relay injects: the seed, one [`Impairment`] per direction, the size of
/// the delay queue and the hold timeout of a reordered datagram.
///
/// The decisions for datagram `i` of direction `d` depend only on `seed`, `d`, `i` and that
/// direction's [`Impairment`] (see [`crate::Planner`]), never on timing.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ImpairSettings {
    /// Seed of the ChaCha8 decision streams.
    pub seed: u64,
    /// Host -> board impairments.
    pub to_board: Impairment,
    /// Board -> host impairments.
    pub to_host: Impairment,
    /// Delay-queue slots (datagrams, both directions together, held datagrams included);
    /// a datagram that finds the queue full is lost and counted as `queue_overflow`.
    pub queue_capacity: usize,
    /// A held (reordered) datagram whose successor has not arrived after this long is sent
    /// anyway (counted as `hold_timeouts`); 0 waits for the successor or the stop. Keeps a
    /// request-response (lockstep) exchange from stalling forever.
    pub hold_timeout_ns: u64,
}

impl Default for ImpairSettings {
    fn default() -> Self {
        ImpairSettings {
            seed: 0,
            to_board: Impairment::NONE,
            to_host: Impairment::NONE,
            queue_capacity: DEFAULT_QUEUE_CAPACITY,
            hold_timeout_ns: DEFAULT_HOLD_TIMEOUT_NS,
        }
    }
}

impl ImpairSettings {
    /// One impairment for the directions `filter` selects (the others untouched).
    pub fn uniform(seed: u64, impairment: Impairment, filter: DirectionFilter) -> Self {
        let pick = |d| {
            if filter.includes(d) {
                impairment
            } else {
                Impairment::NONE
            }
        };
        ImpairSettings {
            seed,
            to_board: pick(Direction::ToBoard),
            to_host: pick(Direction::ToHost),
            ..ImpairSettings::default()
        }
    }

    /// The impairment of `direction`.
    pub fn for_direction(&self, direction: Direction) -> &Impairment {
        match direction {
            Direction::ToBoard => &self.to_board,
            Direction::ToHost => &self.to_host,
        }
    }

    /// Checks every field; the error names the first invalid one (`to_board.drop`,
    /// `queue_capacity`, ...).
    pub fn validate(&self) -> Result<(), ImpairError> {
        self.to_board.validate("to_board")?;
        self.to_host.validate("to_host")?;
        if self.queue_capacity == 0 || self.queue_capacity > MAX_QUEUE_CAPACITY {
            return Err(ImpairError::InvalidSetting {
                field: "queue_capacity".to_string(),
                reason: format!(
                    "must be in [1, {MAX_QUEUE_CAPACITY}], got {}",
                    self.queue_capacity
                ),
            });
        }
        if self.hold_timeout_ns > MAX_DELAY_NS {
            return Err(ImpairError::InvalidSetting {
                field: "hold_timeout_ns".to_string(),
                reason: format!("at most {MAX_DELAY_NS} ns, got {}", self.hold_timeout_ns),
            });
        }
        Ok(())
    }

    /// Parses and validates settings from TOML text.
    pub fn from_toml(text: &str) -> Result<Self, ImpairError> {
        let settings: ImpairSettings =
            toml::from_str(text).map_err(|e| ImpairError::Parse(e.to_string()))?;
        settings.validate()?;
        Ok(settings)
    }
}
