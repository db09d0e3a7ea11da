//! `rsm-impair`: fault injection without kernel help. A UDP relay between the host (the
//! bridge) and the board (the I/O endpoint) that drops, duplicates, reorders, delays and
//! corrupts datagrams with seeded probabilities, per direction, and counts exactly what it
//! did.
//!
//! * [`Relay`] binds `listen` (where the host sends) and forwards every datagram to
//!   `forward` (the board); datagrams from `forward` go back to the last host peer seen.
//! * [`ImpairSettings`] holds one [`Impairment`] per [`Direction`] and validates itself
//!   (the error names the field); it deserialises from TOML.
//! * Decisions come from [`Planner`]: datagram `i` of direction `d` gets ChaCha8 block `i`
//!   of stream `d` of the seed, so the same seed and the same datagram sequence give the
//!   same decisions whatever the timing.
//! * Counters ([`Stats`]) are live atomics ([`SharedStats`]) and JSON at the end; the
//!   optional event log ([`Event`]) says, per datagram, what was injected.
//! * [`ImpairArgs`] and [`run_cli`] are the `rsm-hil impair` command.
//!
//! No heap allocation per datagram: the receive buffer, the delay queue (a preallocated
//! pool of [`MAX_DATAGRAM`]-byte slots and a heap of its capacity) and the event log are
//! all allocated before the first datagram.

mod cli;
mod plan;
mod relay;
mod settings;
mod stats;

use std::net::SocketAddr;
use std::path::PathBuf;

pub use cli::{ImpairArgs, install_stop_signals, run_cli};
pub use plan::{DRAWS_PER_DATAGRAM, Draws, Event, Planner};
pub use relay::{MAX_DATAGRAM, POLL_INTERVAL, Relay, RelayConfig, RelayHandle, RelayOutcome};
pub use settings::{
    DEFAULT_HOLD_TIMEOUT_NS, DEFAULT_QUEUE_CAPACITY, Direction, DirectionFilter, ImpairSettings,
    Impairment, MAX_DELAY_NS, MAX_QUEUE_CAPACITY,
};
pub use stats::{DirectionStats, SharedStats, Stats};

/// Everything that can go wrong in the relay.
#[derive(Debug, thiserror::Error)]
pub enum ImpairError {
    /// A setting out of its range; `field` names it (`to_board.drop`, `--delay-ns`, ...).
    #[error("invalid impairment setting `{field}`: {reason}")]
    InvalidSetting {
        /// The field (settings path or command-line flag).
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// Settings text that does not parse.
    #[error("cannot parse the impairment settings: {0}")]
    Parse(String),
    /// A socket that cannot be bound.
    #[error("cannot bind UDP {addr}: {source}")]
    Bind {
        /// The address.
        addr: SocketAddr,
        /// The OS error.
        source: std::io::Error,
    },
    /// A file that cannot be read or written.
    #[error("cannot access {path}: {source}")]
    File {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// Any other I/O error of the relay.
    #[error("relay I/O error: {0}")]
    Io(#[from] std::io::Error),
    /// The relay thread panicked.
    #[error("the relay thread panicked")]
    Panicked,
}

impl ImpairError {
    /// The field named by an [`ImpairError::InvalidSetting`].
    pub fn field(&self) -> Option<&str> {
        match self {
            ImpairError::InvalidSetting { field, .. } => Some(field),
            _ => None,
        }
    }
}
