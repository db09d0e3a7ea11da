//! Property tests of the receive tracker (`RxTracker::receive`, what the bridge and the
//! board run on every datagram that arrives), issue 15 point 4; the frame decoder itself is
//! fuzzed in `fuzz.rs`. Fixed seeds, 2000 sequences of 1 to 200 datagrams each, for the host
//! tracker (MEAS periodic) and the board tracker (ACT periodic):
//! - datagrams: periodic frames of the tracker's session (sometimes another's) with periods
//!   near the expected one, far ahead, far behind, before the first period and `NO_PERIOD`;
//!   control frames of every kind; frames of the other direction; resealed and unsealed
//!   mutations of valid frames; random bytes;
//! - never a panic, and every datagram is counted exactly once in the class its outcome
//!   names (a decode error in its error's counter, so the class is never lost);
//! - the classification of periodic frames equals a reference model that remembers every
//!   period received (the tracker keeps a 64-period bitmap): in order, gap (with the periods
//!   skipped), duplicate, late or stale, and the next expected period follows.

mod common;

use std::collections::BTreeSet;

use common::{encode, golden_frames, reseal};
use proptest::prelude::*;
use proptest::test_runner::{Config, FileFailurePersistence, RngSeed};
use rsm_wire::{
    Frame, InvalidDatagram, Kind, NO_PERIOD, Payload, Received, Rx, RxCounters, RxTracker,
    WireError, decode, decode_prefix,
};

const SESSION: u64 = 0x0123_4567_89AB_CDEF;
const FIRST: u64 = 1000;
const WINDOW: u64 = 64;

fn config(seed: u64) -> Config {
    Config {
        cases: 2000,
        rng_seed: RngSeed::Fixed(seed),
        failure_persistence: Some(Box::new(FileFailurePersistence::Direct(
            "tests/fuzz_tracker.proptest-regressions",
        ))),
        ..Config::default()
    }
}

/// What to send, relative to the tracker's state at the time.
#[derive(Debug, Clone)]
enum Datagram {
    /// A periodic frame of `session` (or the tracker's) at `next + offset`.
    Periodic {
        offset: i64,
        other_session: Option<u64>,
    },
    /// A periodic frame at an absolute period.
    PeriodicAt(u64),
    /// Golden frame `index` (any kind) with the tracker's session, or another.
    Golden { index: usize, other_session: bool },
    /// Golden frame `index` with bytes changed, resealed or not.
    Mutated {
        index: usize,
        at: usize,
        mask: u8,
        reseal: bool,
        cut: Option<usize>,
    },
    /// Random bytes.
    Random(Vec<u8>),
}

fn datagram() -> impl Strategy<Value = Datagram> {
    prop_oneof![
        6 => (-3_i64..4, proptest::option::weighted(0.05, any::<u64>()))
            .prop_map(|(offset, other_session)| Datagram::Periodic { offset, other_session }),
        1 => prop_oneof![-200_i64..-60, 60_i64..200, Just(i64::MIN), Just(i64::MAX)]
            .prop_map(|offset| Datagram::Periodic { offset, other_session: None }),
        1 => prop_oneof![Just(0), Just(FIRST - 1), Just(FIRST), Just(NO_PERIOD), Just(NO_PERIOD - 1), any::<u64>()]
            .prop_map(Datagram::PeriodicAt),
        2 => (0_usize..7, any::<bool>()).prop_map(|(index, other_session)| Datagram::Golden { index, other_session }),
        2 => (0_usize..7, any::<usize>(), 1_u8..=255, any::<bool>(), proptest::option::of(any::<usize>()))
            .prop_map(|(index, at, mask, reseal, cut)| Datagram::Mutated { index, at, mask, reseal, cut }),
        1 => proptest::collection::vec(any::<u8>(), 0..400).prop_map(Datagram::Random),
    ]
}

/// The periodic frame of the tracker's direction (a golden MEAS or ACT) at `period`.
fn periodic_frame(kind: Kind, session_id: u64, period: u64) -> Vec<u8> {
    let mut frame: Frame = golden_frames()
        .into_iter()
        .find(|f| f.kind() == kind)
        .expect("a golden frame of the periodic kind");
    frame.header.session_id = session_id;
    frame.header.period = period;
    encode(&frame)
}

fn bytes_of(d: &Datagram, kind: Kind, next: u64) -> Vec<u8> {
    match d {
        Datagram::Periodic {
            offset,
            other_session,
        } => {
            let period = next.saturating_add_signed(*offset);
            periodic_frame(kind, other_session.unwrap_or(SESSION), period)
        }
        Datagram::PeriodicAt(period) => periodic_frame(kind, SESSION, *period),
        Datagram::Golden {
            index,
            other_session,
        } => {
            let mut frame = golden_frames()[*index];
            frame.header.session_id = if *other_session { SESSION ^ 1 } else { SESSION };
            frame.header.period = next;
            encode(&frame)
        }
        Datagram::Mutated {
            index,
            at,
            mask,
            reseal: seal,
            cut,
        } => {
            let mut bytes = encode(&golden_frames()[*index]);
            let n = bytes.len();
            bytes[at % n] ^= mask;
            if let Some(cut) = cut {
                bytes.truncate(cut % (n + 1));
            }
            if *seal && bytes.len() >= 4 {
                reseal(&mut bytes);
            }
            bytes
        }
        Datagram::Random(bytes) => bytes.clone(),
    }
}

/// The reference model of the periodic stream: every period received.
struct Model {
    next: u64,
    received: BTreeSet<u64>,
}

impl Model {
    fn classify(&mut self, session_id: u64, period: u64) -> Rx {
        if session_id != SESSION {
            return Rx::WrongSession { got: session_id };
        }
        if period == NO_PERIOD || period < FIRST {
            return Rx::Stale;
        }
        if period >= self.next {
            let lost = period - self.next;
            self.next = period + 1;
            self.received.insert(period);
            return if lost == 0 {
                Rx::InOrder
            } else {
                Rx::Gap { lost }
            };
        }
        if self.next - 1 - period >= WINDOW {
            return Rx::Stale;
        }
        if self.received.insert(period) {
            Rx::Late
        } else {
            Rx::Duplicate
        }
    }
}

/// The counter each outcome must move, as a copy of `before` with that one counter + 1.
fn expected_counters(before: &RxCounters, outcome: &Received) -> RxCounters {
    let mut c = *before;
    match outcome {
        Received::Fresh { rx, .. } | Received::Dropped { rx, .. } => match rx {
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
        },
        Received::Control(_) => c.control += 1,
        Received::Invalid(InvalidDatagram::UnexpectedKind(_)) => c.decode.unexpected_kind += 1,
        Received::Invalid(InvalidDatagram::Decode(err)) => {
            let d = &mut c.decode;
            match err {
                WireError::TooShort { .. } | WireError::BufferTooSmall { .. } => d.too_short += 1,
                WireError::TooLong { .. } => d.too_long += 1,
                WireError::BadCrc { .. } => d.bad_crc += 1,
                WireError::BadMagic { .. } => d.bad_magic += 1,
                WireError::Version { .. } => d.version += 1,
                WireError::UnknownKind { .. } => d.unknown_kind += 1,
                WireError::LengthMismatch { .. } => d.length_mismatch += 1,
                WireError::ReservedFlags { .. } => d.reserved_flags += 1,
                WireError::BadField { .. } => d.bad_field += 1,
            }
        }
    }
    c
}

fn run(host: bool, datagrams: &[Datagram]) -> Result<(), TestCaseError> {
    let (mut tracker, periodic, control): (RxTracker, Kind, &[Kind]) = if host {
        (
            RxTracker::host(SESSION, FIRST),
            Kind::Meas,
            &[Kind::HelloAck, Kind::Status, Kind::Bye],
        )
    } else {
        (
            RxTracker::board(SESSION, FIRST),
            Kind::Act,
            &[Kind::Hello, Kind::Bye],
        )
    };
    let mut model = Model {
        next: FIRST,
        received: BTreeSet::new(),
    };
    for d in datagrams {
        let bytes = bytes_of(d, periodic, tracker.next_expected());
        let _ = decode_prefix(&bytes);
        let before = *tracker.counters();
        let outcome = tracker.receive(&bytes);
        prop_assert_eq!(
            *tracker.counters(),
            expected_counters(&before, &outcome),
            "{:?}",
            outcome
        );
        match (decode(&bytes), &outcome) {
            (Err(err), Received::Invalid(InvalidDatagram::Decode(e))) => prop_assert_eq!(&err, e),
            (Err(err), other) => {
                return Err(TestCaseError::fail(format!("{err:?} became {other:?}")));
            }
            (Ok(frame), _) => {
                let kind = frame.kind();
                if kind == periodic {
                    let rx = model.classify(frame.header.session_id, frame.header.period);
                    // Frames compare by their bytes (the golden ones carry NaN payloads).
                    match &outcome {
                        Received::Fresh {
                            frame: got,
                            rx: got_rx,
                        } if rx.is_fresh() => {
                            prop_assert_eq!(*got_rx, rx);
                            prop_assert_eq!(encode(got), bytes.clone());
                        }
                        Received::Dropped {
                            frame: got,
                            rx: got_rx,
                        } if !rx.is_fresh() => {
                            prop_assert_eq!(*got_rx, rx);
                            prop_assert_eq!(encode(got), bytes.clone());
                        }
                        other => {
                            return Err(TestCaseError::fail(format!(
                                "{rx:?} expected, got {other:?}"
                            )));
                        }
                    }
                } else if !control.contains(&kind) {
                    prop_assert_eq!(
                        &outcome,
                        &Received::Invalid(InvalidDatagram::UnexpectedKind(kind))
                    );
                } else if kind != Kind::Hello && frame.header.session_id != SESSION {
                    prop_assert!(
                        matches!(
                            outcome,
                            Received::Dropped {
                                rx: Rx::WrongSession { .. },
                                ..
                            }
                        ),
                        "{:?}",
                        outcome
                    );
                } else {
                    prop_assert!(matches!(outcome, Received::Control(_)), "{:?}", outcome);
                    prop_assert!(!matches!(frame.payload, Payload::Meas(_) | Payload::Act(_)));
                }
            }
        }
        prop_assert_eq!(tracker.next_expected(), model.next);
    }
    let c = tracker.counters();
    prop_assert_eq!(
        c.accepted + c.dropped() + c.control,
        datagrams.len() as u64,
        "every datagram is counted once: {:?}",
        c
    );
    Ok(())
}

proptest! {
    #![proptest_config(config(0x5253_4D54_0001))]
    /// The host's tracker (MEAS periodic; HELLO_ACK, STATUS, BYE control).
    #[test]
    fn host_tracker_counts_every_datagram_once(
        datagrams in proptest::collection::vec(datagram(), 1..200)
    ) {
        run(true, &datagrams)?;
    }
}

proptest! {
    #![proptest_config(config(0x5253_4D54_0002))]
    /// The board's tracker (ACT periodic; HELLO, BYE control).
    #[test]
    fn board_tracker_counts_every_datagram_once(
        datagrams in proptest::collection::vec(datagram(), 1..200)
    ) {
        run(false, &datagrams)?;
    }
}
