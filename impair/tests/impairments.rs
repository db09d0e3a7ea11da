//! Each impairment kind alone, at a fixed seed, through a real relay on loopback: what the
//! receivers saw (missing, twice, out of order, bad CRC with the flipped bit) equals the
//! relay's event log and counters exactly, in both directions.

mod common;

use common::{
    Pacing, assert_conservation, assert_observed_equals_injected, injected, observe, run,
    send_ns_of,
};
use rsm_impair::{Direction, DirectionFilter, Event, ImpairSettings, Impairment, Planner};

const N: u64 = 2000;
const SEED: u64 = 0x5EED_2026;

fn settings(impairment: Impairment) -> ImpairSettings {
    let mut s = ImpairSettings::uniform(SEED, impairment, DirectionFilter::Both);
    // Held datagrams wait for their successor (or the stop), never for a clock.
    s.hold_timeout_ns = 0;
    s
}

/// Every event of `direction` in `events` has exactly the flags `allowed` lets through.
fn only_kind(events: &[Event], allowed: fn(&Event) -> bool) {
    for e in events {
        assert!(allowed(e), "unexpected action {e:?}");
    }
}

/// Probability 0 everywhere (with a seed, a delay and a jitter configured): every datagram
/// arrives exactly once, in order, byte for byte; every counter but received/forwarded is 0.
#[test]
fn probability_zero_forwards_everything_untouched() {
    let imp = Impairment {
        delay_ns: 1_000_000,
        jitter_ns: 1_000_000,
        ..Impairment::NONE
    };
    let r = run(settings(imp), N, Pacing::default());
    assert_observed_equals_injected(&r);
    for (d, sent, arrivals) in [
        (Direction::ToBoard, &r.to_board_sent, &r.to_board_arrivals),
        (Direction::ToHost, &r.to_host_sent, &r.to_host_arrivals),
    ] {
        let s = r.outcome.stats.direction(d);
        // Nothing is ever pending, so no tail datagram is added.
        assert_eq!(sent.len() as u64, N, "{d:?}");
        assert_eq!(s.received, N, "{d:?}");
        assert_eq!(s.forwarded, N, "{d:?}");
        assert_eq!(
            [s.dropped, s.duplicated, s.reordered, s.delayed, s.corrupted],
            [0; 5],
            "{d:?}"
        );
        let got: Vec<&[u8]> = arrivals.iter().map(|a| a.bytes.as_slice()).collect();
        let want: Vec<&[u8]> = sent.iter().map(Vec::as_slice).collect();
        assert!(got == want, "{d:?}: in order and bit-identical");
    }
    only_kind(&r.outcome.events, |e| {
        !(e.dropped || e.duplicated || e.reordered || e.delayed || e.corrupted)
    });
}

/// Drop alone (p = 0.1): the missing indices are exactly the dropped ones.
#[test]
fn drop_alone_matches_exactly() {
    let r = run(
        settings(Impairment {
            drop: 0.1,
            ..Impairment::NONE
        }),
        N,
        Pacing::default(),
    );
    assert_observed_equals_injected(&r);
    only_kind(&r.outcome.events, |e| {
        !(e.duplicated || e.reordered || e.delayed || e.corrupted)
    });
    for d in Direction::ALL {
        let dropped = r.outcome.stats.direction(d).dropped;
        // Binomial(2000, 0.1): mean 200, sd 13.4; 6 sd either side.
        assert!((120..=280).contains(&dropped), "{d:?}: {dropped} dropped");
    }
}

/// Duplicate alone (p = 0.1): the indices seen twice are exactly the duplicated ones.
#[test]
fn duplicate_alone_matches_exactly() {
    let r = run(
        settings(Impairment {
            duplicate: 0.1,
            ..Impairment::NONE
        }),
        N,
        Pacing::default(),
    );
    assert_observed_equals_injected(&r);
    only_kind(&r.outcome.events, |e| {
        !(e.dropped || e.reordered || e.delayed || e.corrupted)
    });
    for d in Direction::ALL {
        let s = r.outcome.stats.direction(d);
        assert!((120..=280).contains(&s.duplicated), "{d:?}: {s:?}");
        assert_eq!(s.forwarded, s.received + s.duplicated);
    }
}

/// Reorder alone (p = 0.1): the indices that arrive after their successor are exactly
/// the reordered ones, and each arrives right after its successor.
#[test]
fn reorder_alone_matches_exactly() {
    let r = run(
        settings(Impairment {
            reorder: 0.1,
            ..Impairment::NONE
        }),
        N,
        Pacing::default(),
    );
    assert_observed_equals_injected(&r);
    only_kind(&r.outcome.events, |e| {
        !(e.dropped || e.duplicated || e.delayed || e.corrupted)
    });
    for (d, arrivals) in [
        (Direction::ToBoard, &r.to_board_arrivals),
        (Direction::ToHost, &r.to_host_arrivals),
    ] {
        let s = r.outcome.stats.direction(d);
        // Bernoulli(0.1) thinned by "not right after a held one": about 0.1/1.1 per datagram.
        assert!((100..=280).contains(&s.reordered), "{d:?}: {s:?}");
        let order: Vec<u64> = arrivals
            .iter()
            .map(|a| common::index_of(&a.bytes))
            .collect();
        for e in r
            .outcome
            .events
            .iter()
            .filter(|e| e.direction == d && e.reordered)
        {
            let pos = order
                .iter()
                .position(|&i| i == e.index)
                .expect("held datagram arrives");
            // Right after its successor (the tail guarantees it has one).
            assert_eq!(pos.checked_sub(1).map(|p| order[p]), Some(e.index + 1));
        }
    }
}

/// Corrupt alone (p = 0.1): the datagrams with a bad CRC are exactly the corrupted ones,
/// and each differs from what was sent in exactly the logged bit.
#[test]
fn corrupt_alone_matches_exactly() {
    let r = run(
        settings(Impairment {
            corrupt: 0.1,
            ..Impairment::NONE
        }),
        N,
        Pacing::default(),
    );
    assert_observed_equals_injected(&r);
    only_kind(&r.outcome.events, |e| {
        !(e.dropped || e.duplicated || e.reordered || e.delayed)
    });
    for d in Direction::ALL {
        let s = r.outcome.stats.direction(d);
        assert!((120..=280).contains(&s.corrupted), "{d:?}: {s:?}");
    }
}

/// Delay alone (p = 0.3, 2 ms fixed + up to 1 ms): every datagram arrives once, the delayed
/// ones exactly as logged, each at least its logged delay after it was sent (and the
/// logged delay within [fixed, fixed + jitter]).
#[test]
fn delay_alone_adds_at_least_the_delay() {
    const FIXED: u64 = 2_000_000;
    const JITTER: u64 = 1_000_000;
    let r = run(
        settings(Impairment {
            delay: 0.3,
            delay_ns: FIXED,
            jitter_ns: JITTER,
            ..Impairment::NONE
        }),
        N,
        Pacing::default(),
    );
    let events = &r.outcome.events;
    only_kind(events, |e| {
        !(e.dropped || e.duplicated || e.reordered || e.corrupted)
    });
    for (d, sent, arrivals) in [
        (Direction::ToBoard, &r.to_board_sent, &r.to_board_arrivals),
        (Direction::ToHost, &r.to_host_sent, &r.to_host_arrivals),
    ] {
        let s = r.outcome.stats.direction(d);
        assert_conservation(s, &format!("{d:?}"));
        assert_eq!(s.forwarded, s.received);
        assert_eq!(
            s.received, N,
            "{d:?}: no loss, so the board echoed each one once"
        );
        assert_eq!(
            common::counts_from_stats(s),
            common::counts_from_log(events, d)
        );
        // Binomial(2000, 0.3): mean 600, sd 20.5.
        assert!((480..=720).contains(&s.delayed), "{d:?}: {s:?}");
        let seen = observe(sent, arrivals);
        assert!(seen.missing.is_empty() && seen.duplicated.is_empty());
        assert!(seen.corrupted.is_empty());
        assert_eq!(injected(events, d).missing, Vec::<u64>::new());
        let mut min_excess = i128::MAX;
        for a in arrivals {
            let idx = common::index_of(&a.bytes) as usize;
            let e = events
                .iter()
                .find(|e| e.direction == d && e.index == idx as u64)
                .expect("logged");
            assert!(!a.after_stop, "delayed datagrams went at their due time");
            if e.delayed {
                assert!((FIXED..=FIXED + JITTER).contains(&e.delay_ns), "{e:?}");
                let latency = a.at_ns - send_ns_of(&a.bytes);
                assert!(
                    latency >= e.delay_ns,
                    "{d:?} #{idx}: latency {latency} ns < delay {} ns",
                    e.delay_ns
                );
                min_excess = min_excess.min(i128::from(latency) - i128::from(FIXED));
            } else {
                assert_eq!(e.delay_ns, 0);
            }
        }
        assert!(min_excess >= 0, "{d:?}: added latency >= the fixed delay");
    }
}

/// The same seed twice gives the same event log even under different pacing (bursts of
/// 64 vs one datagram at a time with sleeps), that log is what [`Planner`] predicts
/// offline, and another seed gives another log.
#[test]
fn same_seed_same_log_and_other_seed_another() {
    const M: u64 = 600;
    let imp = Impairment {
        drop: 0.05,
        duplicate: 0.05,
        reorder: 0.05,
        delay: 0.05,
        delay_ns: 200_000,
        jitter_ns: 300_000,
        corrupt: 0.05,
    };
    let burst = Pacing {
        window: 32,
        ..Pacing::default()
    };
    let slow = Pacing {
        window: 1,
        sleep_every_datagram: std::time::Duration::from_micros(200),
    };
    let a = run(settings(imp), M, burst);
    let b = run(settings(imp), M, slow);
    let mut other = settings(imp);
    other.seed = SEED + 1;
    let c = run(other, M, burst);

    let by_direction = |events: &[Event], d: Direction| -> Vec<Event> {
        events
            .iter()
            .filter(|e| e.direction == d)
            .copied()
            .collect()
    };
    for d in Direction::ALL {
        let (ea, eb, ec) = (
            by_direction(&a.outcome.events, d),
            by_direction(&b.outcome.events, d),
            by_direction(&c.outcome.events, d),
        );
        // Tail datagrams (added only when something stayed held) may lengthen a run: the
        // common prefix is compared, and it covers at least the M datagrams sent.
        let k = ea.len().min(eb.len());
        assert!(k as u64 >= M * 8 / 10, "{d:?}: {k} events in common");
        if d == Direction::ToBoard {
            assert!(k as u64 >= M);
        }
        assert_eq!(ea[..k], eb[..k], "{d:?}: same seed, same log");
        let kc = k.min(ec.len());
        assert_ne!(ea[..kc], ec[..kc], "{d:?}: other seed, other log");
        // Offline prediction from the lengths alone.
        let mut planner = Planner::new(&settings(imp), d);
        let predicted: Vec<Event> = ea
            .iter()
            .map(|e| planner.plan(usize::from(e.len)))
            .collect();
        assert_eq!(ea, predicted, "{d:?}: the relay follows the planner");
        for r in [&a, &b, &c] {
            assert_eq!(
                common::counts_from_stats(r.outcome.stats.direction(d)),
                common::counts_from_log(&r.outcome.events, d)
            );
            assert_conservation(r.outcome.stats.direction(d), &format!("{d:?}"));
        }
    }
}
