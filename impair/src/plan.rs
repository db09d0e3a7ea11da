//! The seeded decisions: what happens to datagram `i` of a direction.
//!
//! Each datagram gets its own block of a ChaCha8 stream: the generator is seeded with the
//! relay's seed, its stream number is the direction ([`Direction::stream`]) and its word
//! position is `16 * i`, so exactly [`DRAWS_PER_DATAGRAM`] 64-bit variates (one ChaCha
//! block) are drawn for every datagram, whatever is decided. The draws of datagram `i` thus
//! depend only on the seed, the direction and `i`: neither timing nor the other datagrams
//! change them. The only state carried from one datagram to the next is whether the
//! previous one was held for reordering (a held datagram is released by its successor,
//! which is then not held itself), itself a function of the earlier draws only.
//!
//! Kinds combine as follows: a dropped datagram gets nothing else (and releases a held
//! predecessor at once, so that one is late but not out of order); a corrupted datagram is
//! corrupted in every copy; a held datagram goes out right after its successor, at the
//! successor's (possibly delayed) time; a datagram delayed with jitter can be overtaken by
//! later ones, which the event log shows as `delayed`, not `reordered`.

use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::settings::{Direction, ImpairSettings, Impairment};

/// 64-bit variates drawn per datagram (one ChaCha block of 16 32-bit words).
pub const DRAWS_PER_DATAGRAM: u64 = 8;

/// The raw draws of one datagram, before the precedence rules of [`Planner`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Draws {
    /// The drop draw fell under `drop`.
    pub drop: bool,
    /// The duplicate draw fell under `duplicate`.
    pub duplicate: bool,
    /// The reorder draw fell under `reorder`.
    pub reorder: bool,
    /// The delay draw fell under `delay`.
    pub delay: bool,
    /// `delay_ns` plus the uniform extra in `[0, jitter_ns]`.
    pub delay_ns: u64,
    /// The corrupt draw fell under `corrupt`.
    pub corrupt: bool,
    /// Raw variate choosing the corrupted byte (scaled by the length in [`Planner::plan`]).
    pub corrupt_position: u64,
    /// The bit (0..8) to flip.
    pub corrupt_bit: u8,
}

/// The draws of a direction without impairment: nothing fires.
const NO_DRAWS: Draws = Draws {
    drop: false,
    duplicate: false,
    reorder: false,
    delay: false,
    delay_ns: 0,
    corrupt: false,
    corrupt_position: 0,
    corrupt_bit: 0,
};

/// Uniform in [0, 1) from the top 53 bits.
fn unit(x: u64) -> f64 {
    (x >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// `x` scaled to `[0, n)` (multiply-high; `n > 0`).
fn below(x: u64, n: u64) -> u64 {
    ((u128::from(x) * u128::from(n)) >> 64) as u64
}

/// What happened to one datagram: the relay's event-log entry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Event {
    /// Direction of the datagram.
    pub direction: Direction,
    /// Index of the datagram in its direction (0, 1, 2, ... in the order the relay read
    /// them).
    pub index: u64,
    /// Length in bytes.
    pub len: u16,
    /// Dropped (nothing else applies).
    pub dropped: bool,
    /// One extra copy sent right after it.
    pub duplicated: bool,
    /// Held back and sent right after the next datagram of its direction (or at the hold
    /// timeout, or at the stop).
    pub reordered: bool,
    /// Sent at its due time, `delay_ns` after it was read.
    pub delayed: bool,
    /// The added delay (0 unless `delayed`).
    pub delay_ns: u64,
    /// Bit `corrupt_bit` of byte `corrupt_byte` flipped (in every copy).
    pub corrupted: bool,
    /// The corrupted byte (0 unless `corrupted`).
    pub corrupt_byte: u16,
    /// The flipped bit (0 unless `corrupted`).
    pub corrupt_bit: u8,
    /// Lost because the delay queue was full (set by the relay, never by the planner).
    pub queue_overflow: bool,
}

/// The decision state machine of one direction (what the relay runs; a test can run it
/// too, without any network, to predict the relay's event log).
#[derive(Debug, Clone)]
pub struct Planner {
    rng: ChaCha8Rng,
    direction: Direction,
    impairment: Impairment,
    next_index: u64,
    previous_held: bool,
}

impl Planner {
    /// The planner of `direction` under `settings`, at datagram 0.
    pub fn new(settings: &ImpairSettings, direction: Direction) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(settings.seed);
        rng.set_stream(direction.stream());
        Planner {
            rng,
            direction,
            impairment: *settings.for_direction(direction),
            next_index: 0,
            previous_held: false,
        }
    }

    /// Index the next datagram will get.
    pub fn next_index(&self) -> u64 {
        self.next_index
    }

    /// The raw draws of datagram `index` (pure: no state is read or changed but the
    /// generator position).
    pub fn draws(&mut self, index: u64) -> Draws {
        self.rng
            .set_word_pos(u128::from(index) * u128::from(2 * DRAWS_PER_DATAGRAM));
        let imp = &self.impairment;
        let mut v = [0u64; DRAWS_PER_DATAGRAM as usize];
        for x in &mut v {
            *x = self.rng.next_u64();
        }
        let extra = if imp.jitter_ns == 0 {
            0
        } else if imp.jitter_ns == u64::MAX {
            v[4]
        } else {
            below(v[4], imp.jitter_ns + 1)
        };
        Draws {
            drop: unit(v[0]) < imp.drop,
            duplicate: unit(v[1]) < imp.duplicate,
            reorder: unit(v[2]) < imp.reorder,
            delay: unit(v[3]) < imp.delay,
            delay_ns: imp.delay_ns.saturating_add(extra),
            corrupt: unit(v[5]) < imp.corrupt,
            corrupt_position: v[6],
            corrupt_bit: (v[7] & 7) as u8,
        }
    }

    /// Decides the fate of the next datagram (of `len` bytes) and advances.
    ///
    /// Precedence: a dropped datagram gets nothing else; corruption needs `len > 0`;
    /// reordering needs the previous datagram not held; a held datagram is not delayed.
    pub fn plan(&mut self, len: usize) -> Event {
        let index = self.next_index;
        self.next_index += 1;
        // With nothing to inject every draw loses: skip the generator (same decisions).
        let d = if self.impairment == Impairment::NONE {
            NO_DRAWS
        } else {
            self.draws(index)
        };
        let len16 = u16::try_from(len).unwrap_or(u16::MAX);
        let mut event = Event {
            direction: self.direction,
            index,
            len: len16,
            dropped: false,
            duplicated: false,
            reordered: false,
            delayed: false,
            delay_ns: 0,
            corrupted: false,
            corrupt_byte: 0,
            corrupt_bit: 0,
            queue_overflow: false,
        };
        if d.drop {
            event.dropped = true;
            self.previous_held = false;
            return event;
        }
        if d.corrupt && len > 0 {
            event.corrupted = true;
            event.corrupt_byte = below(d.corrupt_position, len as u64) as u16;
            event.corrupt_bit = d.corrupt_bit;
        }
        event.duplicated = d.duplicate;
        event.reordered = d.reorder && !self.previous_held;
        self.previous_held = event.reordered;
        if d.delay && !event.reordered {
            event.delayed = true;
            event.delay_ns = d.delay_ns;
        }
        event
    }
}
