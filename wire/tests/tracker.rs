//! The receive tracker: every classification (in order, gap, duplicate, late, stale,
//! wrong session, decode errors by class, unexpected kind, control frames) with exact
//! counts, the 64-period window's edges, and `receive` on real datagrams.

mod common;

use common::{encode, reseal};
use rsm_wire::{
    Bye, Frame, Header, InvalidDatagram, Kind, Meas, NO_PERIOD, Payload, Received, Rx, RxCounters,
    RxTracker, Status, WireError,
};

const SID: u64 = 0xABCD;

fn h(period: u64) -> Header {
    Header {
        session_id: SID,
        period,
        send_ns: 0,
    }
}

fn track(t: &mut RxTracker, periods: &[u64]) -> Vec<Rx> {
    periods.iter().map(|&p| t.track(&h(p))).collect()
}

#[test]
fn in_order_stream() {
    let mut t = RxTracker::host(SID, 0);
    let rx = track(&mut t, &[0, 1, 2, 3]);
    assert_eq!(rx, vec![Rx::InOrder; 4]);
    assert_eq!(t.next_expected(), 4);
    assert_eq!(
        *t.counters(),
        RxCounters {
            accepted: 4,
            in_order: 4,
            ..RxCounters::default()
        }
    );
    assert_eq!(t.counters().lost(), 0);
    assert_eq!(t.counters().dropped(), 0);
}

#[test]
fn gaps_count_the_jump() {
    let mut t = RxTracker::host(SID, 0);
    let rx = track(&mut t, &[0, 3, 4, 10]);
    assert_eq!(
        rx,
        vec![
            Rx::InOrder,
            Rx::Gap { lost: 2 },
            Rx::InOrder,
            Rx::Gap { lost: 5 }
        ]
    );
    let c = t.counters();
    assert_eq!((c.accepted, c.gaps, c.gap_lost, c.lost()), (4, 2, 7, 7));
    // The first frame itself may be late: a gap from the first period.
    let mut t = RxTracker::host(SID, 100);
    assert_eq!(t.track(&h(102)), Rx::Gap { lost: 2 });
}

#[test]
fn duplicates_of_the_newest_and_of_older_periods() {
    let mut t = RxTracker::host(SID, 0);
    let rx = track(&mut t, &[0, 1, 1, 2, 0, 2]);
    assert_eq!(
        rx,
        vec![
            Rx::InOrder,
            Rx::InOrder,
            Rx::Duplicate,
            Rx::InOrder,
            Rx::Duplicate,
            Rx::Duplicate
        ]
    );
    assert_eq!(t.counters().duplicates, 3);
    assert_eq!(t.counters().accepted, 3);
}

#[test]
fn reordered_frames_are_late_once_then_duplicates() {
    let mut t = RxTracker::host(SID, 0);
    // 1 and 2 swapped, then 2's copy arrives again.
    let rx = track(&mut t, &[0, 2, 1, 1, 3]);
    assert_eq!(
        rx,
        vec![
            Rx::InOrder,
            Rx::Gap { lost: 1 },
            Rx::Late,
            Rx::Duplicate,
            Rx::InOrder
        ]
    );
    let c = t.counters();
    assert_eq!((c.gap_lost, c.late, c.lost(), c.duplicates), (1, 1, 0, 1));
    assert!(!Rx::Late.is_fresh() && Rx::Gap { lost: 1 }.is_fresh());
}

#[test]
fn window_edges_and_stale_frames() {
    let mut t = RxTracker::host(SID, 0);
    t.track(&h(0));
    assert_eq!(t.track(&h(100)), Rx::Gap { lost: 99 });
    // 100 - 63 = 37 is the oldest period in the window, 36 is beyond it.
    assert_eq!(t.track(&h(37)), Rx::Late);
    assert_eq!(t.track(&h(37)), Rx::Duplicate);
    assert_eq!(t.track(&h(36)), Rx::Stale);
    assert_eq!(t.track(&h(0)), Rx::Stale);
    // A jump larger than the window clears it: nothing older is known to have arrived.
    assert_eq!(t.track(&h(300)), Rx::Gap { lost: 199 });
    assert_eq!(t.track(&h(299)), Rx::Late);
    assert_eq!(t.track(&h(100)), Rx::Stale);
    let c = t.counters();
    assert_eq!((c.late, c.stale, c.duplicates), (2, 3, 1));
    assert_eq!(c.lost(), 99 + 199 - 2);
}

#[test]
fn before_the_first_period_and_no_period_are_stale() {
    let mut t = RxTracker::host(SID, 10);
    assert_eq!(t.track(&h(9)), Rx::Stale);
    assert_eq!(t.track(&h(10)), Rx::InOrder);
    assert_eq!(t.track(&h(NO_PERIOD)), Rx::Stale);
    assert_eq!(t.track(&h(11)), Rx::InOrder);
    assert_eq!(t.counters().stale, 2);
}

#[test]
fn wrong_session_changes_nothing_else() {
    let mut t = RxTracker::host(SID, 0);
    t.track(&h(0));
    let old = Header {
        session_id: SID - 1,
        period: 1,
        send_ns: 0,
    };
    assert_eq!(t.track(&old), Rx::WrongSession { got: SID - 1 });
    assert_eq!(t.next_expected(), 1);
    assert_eq!(t.track(&h(1)), Rx::InOrder);
    assert_eq!(t.counters().wrong_session, 1);
    assert_eq!(t.counters().dropped(), 1);
}

fn meas_frame(session_id: u64, period: u64) -> Vec<u8> {
    encode(&Frame {
        header: Header {
            session_id,
            period,
            send_ns: 1,
        },
        payload: Payload::Meas(Meas::default()),
    })
}

#[test]
fn receive_classifies_datagrams() {
    let mut t = RxTracker::host(SID, 0);
    assert!(matches!(
        t.receive(&meas_frame(SID, 0)),
        Received::Fresh {
            rx: Rx::InOrder,
            ..
        }
    ));
    assert!(matches!(
        t.receive(&meas_frame(SID, 0)),
        Received::Dropped {
            rx: Rx::Duplicate,
            ..
        }
    ));
    assert!(matches!(
        t.receive(&meas_frame(7, 1)),
        Received::Dropped {
            rx: Rx::WrongSession { got: 7 },
            ..
        }
    ));
    let mut bad = meas_frame(SID, 1);
    bad[60] ^= 4;
    assert!(matches!(
        t.receive(&bad),
        Received::Invalid(InvalidDatagram::Decode(WireError::BadCrc { .. }))
    ));
    let mut magic = meas_frame(SID, 1);
    magic[0] = b'X';
    reseal(&mut magic);
    let mut version = meas_frame(SID, 1);
    version[4] = 2;
    reseal(&mut version);
    let mut kind = meas_frame(SID, 1);
    kind[6] = 9;
    reseal(&mut kind);
    let mut len = meas_frame(SID, 1);
    len[32] = 0;
    reseal(&mut len);
    let mut flags = meas_frame(SID, 1);
    flags[37] = 1;
    reseal(&mut flags);
    let mut field = meas_frame(SID, 1);
    field[200] = 1;
    reseal(&mut field);
    for d in [&magic, &version, &kind, &len, &flags, &field] {
        assert!(matches!(t.receive(d), Received::Invalid(_)));
    }
    assert!(matches!(t.receive(&[0; 10]), Received::Invalid(_)));
    assert!(matches!(t.receive(&[0; 2000]), Received::Invalid(_)));
    let mut short = meas_frame(SID, 1);
    short.truncate(250);
    reseal(&mut short);
    assert!(matches!(t.receive(&short), Received::Invalid(_)));
    // An ACT at the host is an unexpected kind.
    let act = encode(&Frame {
        header: h(1),
        payload: Payload::Act(rsm_wire::Act::default()),
    });
    assert!(matches!(
        t.receive(&act),
        Received::Invalid(InvalidDatagram::UnexpectedKind(Kind::Act))
    ));
    // Control frames: this session's pass, another session's are dropped.
    let status = encode(&Frame {
        header: h(1),
        payload: Payload::Status(Status::default()),
    });
    assert!(matches!(t.receive(&status), Received::Control(_)));
    let bye_old = encode(&Frame {
        header: Header {
            session_id: 1,
            ..h(1)
        },
        payload: Payload::Bye(Bye::default()),
    });
    assert!(matches!(
        t.receive(&bye_old),
        Received::Dropped {
            rx: Rx::WrongSession { got: 1 },
            ..
        }
    ));
    assert!(matches!(
        t.receive(&meas_frame(SID, 3)),
        Received::Fresh {
            rx: Rx::Gap { lost: 2 },
            ..
        }
    ));
    let c = *t.counters();
    let d = c.decode;
    assert_eq!(
        (
            d.bad_crc,
            d.bad_magic,
            d.version,
            d.unknown_kind,
            d.length_mismatch,
            d.reserved_flags,
            d.bad_field,
            d.too_short,
            d.too_long,
            d.unexpected_kind
        ),
        (1, 1, 1, 1, 1, 1, 1, 2, 1, 1)
    );
    assert_eq!(d.total(), 11);
    assert_eq!(
        (
            c.accepted,
            c.duplicates,
            c.wrong_session,
            c.control,
            c.gap_lost
        ),
        (2, 1, 2, 1, 2)
    );
    assert_eq!(c.dropped(), 1 + 2 + 11);
}

#[test]
fn board_tracker_passes_hello_of_any_session() {
    let mut t = RxTracker::board(SID, 0);
    let hello = encode(&Frame {
        header: Header {
            session_id: 42, // the host's nonce
            ..h(0)
        },
        payload: Payload::Hello(rsm_wire::Hello::default()),
    });
    assert!(matches!(t.receive(&hello), Received::Control(_)));
    assert!(matches!(
        t.receive(&meas_frame(SID, 0)),
        Received::Invalid(InvalidDatagram::UnexpectedKind(Kind::Meas))
    ));
    assert_eq!(t.session_id(), SID);
}
