//! The relay's counters: shared atomics while it runs, a [`Stats`] snapshot (JSON) at the end.

use std::sync::atomic::{AtomicU64, Ordering};

use serde::{Deserialize, Serialize};

use crate::settings::Direction;

/// The counters of one direction.
///
/// Once the relay has stopped (and flushed), for each direction
/// `received - dropped - queue_overflow + duplicated == forwarded + send_errors`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct DirectionStats {
    /// Datagrams read and given an index (the event log has one entry each).
    pub received: u64,
    /// Datagrams sent on (each copy of a duplicated one counts).
    pub forwarded: u64,
    /// Datagrams dropped on purpose.
    pub dropped: u64,
    /// Datagrams sent twice.
    pub duplicated: u64,
    /// Datagrams held back and sent after their successor.
    pub reordered: u64,
    /// Datagrams delayed.
    pub delayed: u64,
    /// Datagrams with one bit flipped.
    pub corrupted: u64,
    /// Datagrams lost because the delay queue was full.
    pub queue_overflow: u64,
    /// Held datagrams released by the hold timeout instead of by their successor.
    pub hold_timeouts: u64,
    /// Datagrams longer than [`crate::MAX_DATAGRAM`], discarded without an index.
    pub oversize: u64,
    /// Sends that failed (the copy is lost).
    pub send_errors: u64,
    /// Datagrams waiting in the delay queue or held (a gauge; 0 after the stop).
    pub pending: u64,
}

/// Everything counted, both directions.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Stats {
    /// The seed of the decisions.
    pub seed: u64,
    /// Host -> board.
    pub to_board: DirectionStats,
    /// Board -> host.
    pub to_host: DirectionStats,
    /// Board -> host datagrams discarded (without an index) before any host peer was seen.
    pub no_peer: u64,
    /// Datagrams on the forward socket from another address than `forward`, discarded.
    pub foreign: u64,
    /// Receive errors other than "nothing to read".
    pub recv_errors: u64,
    /// Events not logged because the event log was full.
    pub events_lost: u64,
    /// Seconds the relay ran.
    pub elapsed_s: f64,
}

impl Stats {
    /// The counters of `direction`.
    pub fn direction(&self, direction: Direction) -> &DirectionStats {
        match direction {
            Direction::ToBoard => &self.to_board,
            Direction::ToHost => &self.to_host,
        }
    }

    /// Pretty JSON.
    pub fn to_json(&self) -> String {
        // Serialising plain integers and a float cannot fail; fall back to the Debug form.
        serde_json::to_string_pretty(self).unwrap_or_else(|_| format!("{self:?}"))
    }
}

/// The live counters of one direction.
#[derive(Debug, Default)]
pub struct SharedDirection {
    pub(crate) received: AtomicU64,
    pub(crate) forwarded: AtomicU64,
    pub(crate) dropped: AtomicU64,
    pub(crate) duplicated: AtomicU64,
    pub(crate) reordered: AtomicU64,
    pub(crate) delayed: AtomicU64,
    pub(crate) corrupted: AtomicU64,
    pub(crate) queue_overflow: AtomicU64,
    pub(crate) hold_timeouts: AtomicU64,
    pub(crate) oversize: AtomicU64,
    pub(crate) send_errors: AtomicU64,
    pub(crate) pending: AtomicU64,
}

pub(crate) fn bump(counter: &AtomicU64) {
    counter.fetch_add(1, Ordering::Relaxed);
}

impl SharedDirection {
    fn snapshot(&self) -> DirectionStats {
        let l = |a: &AtomicU64| a.load(Ordering::Relaxed);
        DirectionStats {
            received: l(&self.received),
            forwarded: l(&self.forwarded),
            dropped: l(&self.dropped),
            duplicated: l(&self.duplicated),
            reordered: l(&self.reordered),
            delayed: l(&self.delayed),
            corrupted: l(&self.corrupted),
            queue_overflow: l(&self.queue_overflow),
            hold_timeouts: l(&self.hold_timeouts),
            oversize: l(&self.oversize),
            send_errors: l(&self.send_errors),
            pending: l(&self.pending),
        }
    }
}

/// The counters while the relay runs (shared with [`std::sync::Arc`]; each counter is
/// exact, a snapshot taken while running is not one instant across counters).
#[derive(Debug, Default)]
pub struct SharedStats {
    pub(crate) seed: u64,
    pub(crate) directions: [SharedDirection; 2],
    pub(crate) no_peer: AtomicU64,
    pub(crate) foreign: AtomicU64,
    pub(crate) recv_errors: AtomicU64,
    pub(crate) events_lost: AtomicU64,
    pub(crate) elapsed_ns: AtomicU64,
}

impl SharedStats {
    pub(crate) fn new(seed: u64) -> Self {
        SharedStats {
            seed,
            ..SharedStats::default()
        }
    }

    pub(crate) fn dir(&self, direction: Direction) -> &SharedDirection {
        &self.directions[direction.as_index()]
    }

    /// The counters now.
    pub fn snapshot(&self) -> Stats {
        Stats {
            seed: self.seed,
            to_board: self.directions[0].snapshot(),
            to_host: self.directions[1].snapshot(),
            no_peer: self.no_peer.load(Ordering::Relaxed),
            foreign: self.foreign.load(Ordering::Relaxed),
            recv_errors: self.recv_errors.load(Ordering::Relaxed),
            events_lost: self.events_lost.load(Ordering::Relaxed),
            elapsed_s: self.elapsed_ns.load(Ordering::Relaxed) as f64 * 1e-9,
        }
    }
}
