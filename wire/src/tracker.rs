//! The receive tracker: per-session classification of the periodic stream (MEAS on the
//! host, ACT on the board) by period index, with counters. Pure logic, no sockets.

use crate::{Frame, Header, Kind, NO_PERIOD, WireError, decode};

/// Periods behind the newest one for which the tracker remembers what arrived.
const WINDOW: u64 = 64;

/// How one frame of the periodic stream was classified.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rx {
    /// The next expected period: apply it.
    InOrder,
    /// Newer than the next expected period: apply it; `lost` periods were skipped.
    Gap {
        /// Periods skipped (counted as lost until they arrive late).
        lost: u64,
    },
    /// A period already received (within the window): drop it.
    Duplicate,
    /// An older period that had not arrived before (within the window; it was counted in a
    /// gap): reordered, too late to apply, drop it.
    Late,
    /// Older than the window, before the session's first period, or [`NO_PERIOD`]: drop it.
    Stale,
    /// Another session's frame (e.g. a board that restarted): drop it.
    WrongSession {
        /// The frame's session id.
        got: u64,
    },
}

impl Rx {
    /// Whether the frame is new and in the right session (the caller applies it).
    pub const fn is_fresh(self) -> bool {
        matches!(self, Rx::InOrder | Rx::Gap { .. })
    }
}

/// Datagrams that did not decode, by error, plus frames of a kind the stream does not
/// expect.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DecodeErrorCounts {
    /// `TooShort`.
    pub too_short: u64,
    /// `TooLong`.
    pub too_long: u64,
    /// `BadCrc`.
    pub bad_crc: u64,
    /// `BadMagic`.
    pub bad_magic: u64,
    /// `Version`.
    pub version: u64,
    /// `UnknownKind`.
    pub unknown_kind: u64,
    /// `LengthMismatch`.
    pub length_mismatch: u64,
    /// `ReservedFlags`.
    pub reserved_flags: u64,
    /// `BadField`.
    pub bad_field: u64,
    /// Valid frames of a kind this side never receives (e.g. an ACT at the host).
    pub unexpected_kind: u64,
}

impl DecodeErrorCounts {
    /// All of them.
    pub const fn total(&self) -> u64 {
        self.too_short
            + self.too_long
            + self.bad_crc
            + self.bad_magic
            + self.version
            + self.unknown_kind
            + self.length_mismatch
            + self.reserved_flags
            + self.bad_field
            + self.unexpected_kind
    }
}

/// What the tracker counted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RxCounters {
    /// Periodic frames applied ([`Rx::InOrder`] + [`Rx::Gap`]).
    pub accepted: u64,
    /// [`Rx::InOrder`].
    pub in_order: u64,
    /// [`Rx::Gap`] events.
    pub gaps: u64,
    /// Periods skipped by the gaps (sum of `lost`).
    pub gap_lost: u64,
    /// [`Rx::Duplicate`].
    pub duplicates: u64,
    /// [`Rx::Late`] (reordered).
    pub late: u64,
    /// [`Rx::Stale`].
    pub stale: u64,
    /// [`Rx::WrongSession`] (periodic and control frames).
    pub wrong_session: u64,
    /// Control frames (not periodic) of this session.
    pub control: u64,
    /// Datagrams that did not decode.
    pub decode: DecodeErrorCounts,
}

impl RxCounters {
    /// Periods that never arrived as far as known: skipped in gaps and not arrived late.
    pub const fn lost(&self) -> u64 {
        self.gap_lost.saturating_sub(self.late)
    }

    /// Every datagram that was dropped: not applied and not a control frame.
    pub const fn dropped(&self) -> u64 {
        self.duplicates + self.late + self.stale + self.wrong_session + self.decode.total()
    }
}

/// What [`RxTracker::receive`] made of one datagram.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Received {
    /// A periodic frame to apply (`rx` is `InOrder` or `Gap`).
    Fresh {
        /// The frame.
        frame: Frame,
        /// Its classification.
        rx: Rx,
    },
    /// A periodic or control frame that was dropped (duplicate, late, stale, wrong session).
    Dropped {
        /// The frame.
        frame: Frame,
        /// Why.
        rx: Rx,
    },
    /// A control frame of this session (any non-periodic kind this side receives; a HELLO
    /// is passed whatever its session field, which is the host's nonce).
    Control(Frame),
    /// A datagram that did not decode, or a frame of a kind this side never receives.
    Invalid(InvalidDatagram),
}

/// Why a datagram was invalid for [`RxTracker::receive`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum InvalidDatagram {
    /// It did not decode.
    Decode(WireError),
    /// It decoded to a kind this side never receives.
    UnexpectedKind(Kind),
}

/// Classifies the frames of one session's periodic stream.
#[derive(Debug, Clone)]
pub struct RxTracker {
    session_id: u64,
    first_period: u64,
    /// The next period expected in order (one past the newest accepted).
    next: u64,
    /// Bit i: period `next - 1 - i` arrived (a window of 64 periods).
    seen: u64,
    periodic: Kind,
    control: &'static [Kind],
    counters: RxCounters,
}

impl RxTracker {
    /// A tracker for `session_id` whose periodic stream is `periodic` frames starting at
    /// `first_period`; `control` lists the other kinds this side receives.
    pub const fn new(
        session_id: u64,
        first_period: u64,
        periodic: Kind,
        control: &'static [Kind],
    ) -> Self {
        Self {
            session_id,
            first_period,
            next: first_period,
            seen: 0,
            periodic,
            control,
            counters: RxCounters {
                accepted: 0,
                in_order: 0,
                gaps: 0,
                gap_lost: 0,
                duplicates: 0,
                late: 0,
                stale: 0,
                wrong_session: 0,
                control: 0,
                decode: DecodeErrorCounts {
                    too_short: 0,
                    too_long: 0,
                    bad_crc: 0,
                    bad_magic: 0,
                    version: 0,
                    unknown_kind: 0,
                    length_mismatch: 0,
                    reserved_flags: 0,
                    bad_field: 0,
                    unexpected_kind: 0,
                },
            },
        }
    }

    /// The host's tracker: MEAS periodic; STATUS, BYE and HELLO_ACK control.
    pub const fn host(session_id: u64, first_period: u64) -> Self {
        Self::new(
            session_id,
            first_period,
            Kind::Meas,
            &[Kind::HelloAck, Kind::Status, Kind::Bye],
        )
    }

    /// The board's tracker: ACT periodic; HELLO and BYE control.
    pub const fn board(session_id: u64, first_period: u64) -> Self {
        Self::new(
            session_id,
            first_period,
            Kind::Act,
            &[Kind::Hello, Kind::Bye],
        )
    }

    /// The session this tracker accepts.
    pub const fn session_id(&self) -> u64 {
        self.session_id
    }

    /// The next period expected in order.
    pub const fn next_expected(&self) -> u64 {
        self.next
    }

    /// The counters so far.
    pub const fn counters(&self) -> &RxCounters {
        &self.counters
    }

    /// Classifies one periodic frame by its header and counts it.
    pub fn track(&mut self, header: &Header) -> Rx {
        let rx = self.classify(header);
        let c = &mut self.counters;
        match rx {
            Rx::InOrder => {
                c.accepted += 1;
                c.in_order += 1;
            }
            Rx::Gap { lost } => {
                c.accepted += 1;
                c.gaps += 1;
                c.gap_lost += lost;
            }
            Rx::Duplicate => c.duplicates += 1,
            Rx::Late => c.late += 1,
            Rx::Stale => c.stale += 1,
            Rx::WrongSession { .. } => c.wrong_session += 1,
        }
        rx
    }

    fn classify(&mut self, header: &Header) -> Rx {
        if header.session_id != self.session_id {
            return Rx::WrongSession {
                got: header.session_id,
            };
        }
        let p = header.period;
        if p == NO_PERIOD || p < self.first_period {
            return Rx::Stale;
        }
        if p >= self.next {
            let lost = p - self.next;
            let shift = lost + 1;
            self.seen = if shift >= WINDOW {
                1
            } else {
                (self.seen << shift) | 1
            };
            self.next = p + 1;
            return if lost == 0 {
                Rx::InOrder
            } else {
                Rx::Gap { lost }
            };
        }
        let age = self.next - 1 - p;
        if age >= WINDOW {
            return Rx::Stale;
        }
        let bit = 1_u64 << age;
        if self.seen & bit != 0 {
            Rx::Duplicate
        } else {
            self.seen |= bit;
            Rx::Late
        }
    }

    /// Counts a datagram that did not decode.
    pub fn note_error(&mut self, err: &WireError) {
        let d = &mut self.counters.decode;
        match err {
            WireError::TooShort { .. } => d.too_short += 1,
            WireError::TooLong { .. } => d.too_long += 1,
            WireError::BadCrc { .. } => d.bad_crc += 1,
            WireError::BadMagic { .. } => d.bad_magic += 1,
            WireError::Version { .. } => d.version += 1,
            WireError::UnknownKind { .. } => d.unknown_kind += 1,
            WireError::LengthMismatch { .. } => d.length_mismatch += 1,
            WireError::ReservedFlags { .. } => d.reserved_flags += 1,
            WireError::BadField { .. } => d.bad_field += 1,
            // Not a decoding outcome; counted with the malformed ones if a caller passes it.
            WireError::BufferTooSmall { .. } => d.too_short += 1,
        }
    }

    /// Decodes, checks and classifies one datagram, counting it.
    pub fn receive(&mut self, datagram: &[u8]) -> Received {
        let frame = match decode(datagram) {
            Ok(frame) => frame,
            Err(err) => {
                self.note_error(&err);
                return Received::Invalid(InvalidDatagram::Decode(err));
            }
        };
        let kind = frame.kind();
        if kind == self.periodic {
            let rx = self.track(&frame.header);
            return if rx.is_fresh() {
                Received::Fresh { frame, rx }
            } else {
                Received::Dropped { frame, rx }
            };
        }
        if !self.control.contains(&kind) {
            self.counters.decode.unexpected_kind += 1;
            return Received::Invalid(InvalidDatagram::UnexpectedKind(kind));
        }
        if kind != Kind::Hello && frame.header.session_id != self.session_id {
            self.counters.wrong_session += 1;
            return Received::Dropped {
                frame,
                rx: Rx::WrongSession {
                    got: frame.header.session_id,
                },
            };
        }
        self.counters.control += 1;
        Received::Control(frame)
    }
}
