//! Loopback harness: a host (sender + echo reader) and a board (receiver that echoes every
//! datagram as a new numbered one) on 127.0.0.1 with ephemeral ports, around a relay.
//!
//! Every test datagram is `[index u64 x3][send_ns u64][filler][crc32 u32]`, little-endian:
//! the index three times (a single flipped bit is outvoted), the sender's send instant (ns
//! since the harness start), a filler derived from the index, and a CRC-32 over the rest,
//! so a receiver detects any flipped bit and, comparing with what was sent, which one.

#![allow(dead_code)]

use std::collections::BTreeMap;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use rsm_impair::{
    Direction, DirectionStats, Event, ImpairSettings, Relay, RelayConfig, RelayOutcome, SharedStats,
};

/// Header (3 index copies + send instant) and trailer.
pub const HEADER: usize = 32;
pub const TRAILER: usize = 4;

/// Bitwise CRC-32 (IEEE, reflected, as zlib).
pub fn crc32(data: &[u8]) -> u32 {
    let mut crc = 0xFFFF_FFFFu32;
    for &b in data {
        crc ^= u32::from(b);
        for _ in 0..8 {
            let mask = (crc & 1).wrapping_neg();
            crc = (crc >> 1) ^ (0xEDB8_8320 & mask);
        }
    }
    !crc
}

/// A numbered test datagram of `len >= HEADER + TRAILER` bytes.
pub fn make_datagram(index: u64, send_ns: u64, len: usize) -> Vec<u8> {
    let mut d = Vec::with_capacity(len);
    for _ in 0..3 {
        d.extend_from_slice(&index.to_le_bytes());
    }
    d.extend_from_slice(&send_ns.to_le_bytes());
    let mut x = index.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    while d.len() < len - TRAILER {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        d.push(x as u8);
    }
    let crc = crc32(&d);
    d.extend_from_slice(&crc.to_le_bytes());
    d
}

fn u64_at(d: &[u8], at: usize) -> u64 {
    let mut b = [0u8; 8];
    b.copy_from_slice(&d[at..at + 8]);
    u64::from_le_bytes(b)
}

/// The index by bitwise majority of its three copies.
pub fn index_of(d: &[u8]) -> u64 {
    let (a, b, c) = (u64_at(d, 0), u64_at(d, 8), u64_at(d, 16));
    (a & b) | (a & c) | (b & c)
}

pub fn send_ns_of(d: &[u8]) -> u64 {
    u64_at(d, 24)
}

pub fn crc_ok(d: &[u8]) -> bool {
    if d.len() < HEADER + TRAILER {
        return false;
    }
    let n = d.len() - TRAILER;
    let mut b = [0u8; 4];
    b.copy_from_slice(&d[n..]);
    crc32(&d[..n]) == u32::from_le_bytes(b)
}

/// Length of datagram `index`: varies between 40 and 1200 bytes.
pub fn len_for(index: u64) -> usize {
    HEADER + TRAILER + 4 + ((index.wrapping_mul(2_654_435_761) >> 7) % 1164) as usize
}

/// One arrival at a receiver.
#[derive(Debug, Clone)]
pub struct Arrival {
    pub bytes: Vec<u8>,
    pub at_ns: u64,
    /// Arrived after the relay was asked to stop (i.e. flushed at the stop).
    pub after_stop: bool,
}

/// What one direction's receiver saw, reduced.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct Observed {
    /// Sent indices never seen.
    pub missing: Vec<u64>,
    /// Indices seen exactly twice.
    pub duplicated: Vec<u64>,
    /// Indices seen more than twice (never expected).
    pub more_than_twice: Vec<u64>,
    /// Indices that first arrived after their successor.
    pub reordered: Vec<u64>,
    /// Indices with a failing CRC, with the flipped (byte, bit) found against what was sent.
    pub corrupted: BTreeMap<u64, Vec<(usize, u8)>>,
    /// Arrivals whose index was never sent.
    pub unknown: usize,
}

/// Reduces `arrivals` against `sent` (index -> bytes).
pub fn observe(sent: &[Vec<u8>], arrivals: &[Arrival]) -> Observed {
    let n = sent.len() as u64;
    let mut obs = Observed::default();
    let mut count = vec![0u32; sent.len()];
    let mut first_pos = vec![usize::MAX; sent.len()];
    for (pos, a) in arrivals.iter().enumerate() {
        let idx = index_of(&a.bytes);
        if idx >= n {
            obs.unknown += 1;
            continue;
        }
        let i = idx as usize;
        count[i] += 1;
        if first_pos[i] == usize::MAX {
            first_pos[i] = pos;
        }
        if !crc_ok(&a.bytes) {
            let original = &sent[i];
            let mut flips = Vec::new();
            if original.len() == a.bytes.len() {
                for (byte, (x, y)) in original.iter().zip(&a.bytes).enumerate() {
                    let diff = x ^ y;
                    for bit in 0..8u8 {
                        if diff & (1 << bit) != 0 {
                            flips.push((byte, bit));
                        }
                    }
                }
            }
            obs.corrupted.entry(idx).or_insert(flips);
        }
    }
    for i in 0..sent.len() {
        match count[i] {
            0 => obs.missing.push(i as u64),
            1 => {}
            2 => obs.duplicated.push(i as u64),
            _ => obs.more_than_twice.push(i as u64),
        }
        if count[i] == 0 {
            continue;
        }
        let late =
            i + 1 < sent.len() && first_pos[i + 1] != usize::MAX && first_pos[i + 1] < first_pos[i];
        if late {
            obs.reordered.push(i as u64);
        }
    }
    obs
}

/// What the event log says was injected into one direction, in the same shape.
pub fn injected(events: &[Event], direction: Direction) -> Observed {
    let mut obs = Observed::default();
    for e in events.iter().filter(|e| e.direction == direction) {
        if e.dropped {
            obs.missing.push(e.index);
        }
        if e.duplicated {
            obs.duplicated.push(e.index);
        }
        if e.reordered {
            obs.reordered.push(e.index);
        }
        if e.corrupted {
            obs.corrupted
                .insert(e.index, vec![(usize::from(e.corrupt_byte), e.corrupt_bit)]);
        }
    }
    obs
}

/// The counters the event log implies for one direction.
pub fn counts_from_log(events: &[Event], direction: Direction) -> [u64; 6] {
    let mut c = [0u64; 6];
    for e in events.iter().filter(|e| e.direction == direction) {
        c[0] += 1;
        c[1] += u64::from(e.dropped);
        c[2] += u64::from(e.duplicated);
        c[3] += u64::from(e.reordered);
        c[4] += u64::from(e.delayed);
        c[5] += u64::from(e.corrupted);
    }
    c
}

/// The same six counters from the stats.
pub fn counts_from_stats(s: &DirectionStats) -> [u64; 6] {
    [
        s.received,
        s.dropped,
        s.duplicated,
        s.reordered,
        s.delayed,
        s.corrupted,
    ]
}

/// Conservation after the stop: every received datagram is forwarded (twice if
/// duplicated) unless dropped or lost to overflow.
pub fn assert_conservation(s: &DirectionStats, what: &str) {
    assert_eq!(
        s.received - s.dropped - s.queue_overflow + s.duplicated,
        s.forwarded + s.send_errors,
        "{what}: conservation {s:?}"
    );
    assert_eq!(s.pending, 0, "{what}: nothing pending after the stop");
}

/// A run's results.
pub struct RunResult {
    pub outcome: RelayOutcome,
    /// Host -> board: what the host sent and what the board saw.
    pub to_board_sent: Vec<Vec<u8>>,
    pub to_board_arrivals: Vec<Arrival>,
    /// Board -> host: the board's echoes and what the host saw.
    pub to_host_sent: Vec<Vec<u8>>,
    pub to_host_arrivals: Vec<Arrival>,
}

/// How the harness paces the sender.
#[derive(Debug, Clone, Copy)]
pub struct Pacing {
    /// Datagrams allowed ahead of the relay and of each receiver.
    pub window: u64,
    /// Sleep after each datagram (0: none).
    pub sleep_every_datagram: Duration,
}

impl Default for Pacing {
    fn default() -> Self {
        Pacing {
            window: 16,
            sleep_every_datagram: Duration::ZERO,
        }
    }
}

const PATIENCE: Duration = Duration::from_secs(20);

/// A relay state unchanged this long while not settled gets a tail datagram (longer than
/// any delay the tests use, so delayed datagrams normally go at their due time first).
const TAIL_AFTER: Duration = Duration::from_millis(20);

/// Copies still to be sent (signed: a snapshot taken mid-update may be off either way).
fn owed(s: &DirectionStats) -> i128 {
    i128::from(s.received) - i128::from(s.dropped) - i128::from(s.queue_overflow)
        + i128::from(s.duplicated)
        - i128::from(s.forwarded)
        - i128::from(s.send_errors)
}

/// Asks for a large receive buffer (forced where allowed), so a test receiver starved
/// for a moment by a loaded machine loses nothing.
pub fn big_receive_buffer(socket: &UdpSocket) {
    use std::os::fd::AsRawFd;
    let size: libc::c_int = 4 << 20;
    for option in [libc::SO_RCVBUFFORCE, libc::SO_RCVBUF] {
        // SAFETY: a valid socket, a pointer to a live c_int and its size.
        let rc = unsafe {
            libc::setsockopt(
                socket.as_raw_fd(),
                libc::SOL_SOCKET,
                option,
                (&raw const size).cast(),
                std::mem::size_of::<libc::c_int>() as libc::socklen_t,
            )
        };
        if rc == 0 {
            return;
        }
    }
}

fn wait_until(what: &str, mut cond: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !cond() {
        assert!(t0.elapsed() < PATIENCE, "timed out waiting for {what}");
        std::thread::yield_now();
        std::thread::sleep(Duration::from_micros(50));
    }
}

struct Receiver {
    arrivals: Arc<Mutex<Vec<Arrival>>>,
    count: Arc<AtomicU64>,
}

/// Sends `n` numbered datagrams through a relay with `settings`; the board echoes each
/// arrival (while the relay runs) as a new numbered datagram. Returns everything seen.
pub fn run(settings: ImpairSettings, n: u64, pacing: Pacing) -> RunResult {
    let t0 = Instant::now();
    let now_ns = move || t0.elapsed().as_nanos() as u64;
    let loopback: SocketAddr = "127.0.0.1:0".parse().expect("address");

    let board = UdpSocket::bind(loopback).expect("bind board");
    board
        .set_read_timeout(Some(Duration::from_millis(2)))
        .expect("timeout");
    let board_addr = board.local_addr().expect("board addr");
    big_receive_buffer(&board);
    let host = UdpSocket::bind(loopback).expect("bind host");
    host.set_read_timeout(Some(Duration::from_millis(2)))
        .expect("timeout");
    big_receive_buffer(&host);

    let mut config = RelayConfig::new(loopback, board_addr, settings);
    config.event_log_capacity = (4 * n + 64) as usize;
    let relay = Relay::bind(config).expect("relay binds");
    let relay_addr = relay.listen_addr().expect("listen addr");
    let stats: Arc<SharedStats> = relay.shared_stats();
    let handle = relay.spawn().expect("spawn relay");

    let stopped = Arc::new(AtomicBool::new(false));
    let quit = Arc::new(AtomicBool::new(false));

    // Board: record, echo while the relay runs.
    let board_rx = Receiver {
        arrivals: Arc::new(Mutex::new(Vec::new())),
        count: Arc::new(AtomicU64::new(0)),
    };
    let echoes: Arc<Mutex<Vec<Vec<u8>>>> = Arc::new(Mutex::new(Vec::new()));
    let echo_count = Arc::new(AtomicU64::new(0));
    let board_thread = {
        let arrivals = Arc::clone(&board_rx.arrivals);
        let count = Arc::clone(&board_rx.count);
        let echoes = Arc::clone(&echoes);
        let echo_count = Arc::clone(&echo_count);
        let stopped = Arc::clone(&stopped);
        let quit = Arc::clone(&quit);
        std::thread::spawn(move || {
            let mut buf = [0u8; 4096];
            while !quit.load(Ordering::SeqCst) {
                let Ok((len, from)) = board.recv_from(&mut buf) else {
                    continue;
                };
                let after_stop = stopped.load(Ordering::SeqCst);
                let at_ns = now_ns();
                arrivals.lock().expect("lock").push(Arrival {
                    bytes: buf[..len].to_vec(),
                    at_ns,
                    after_stop,
                });
                count.fetch_add(1, Ordering::SeqCst);
                if !after_stop {
                    let e = echo_count.load(Ordering::SeqCst);
                    let echo = make_datagram(e, now_ns(), len_for(e + 7919));
                    board.send_to(&echo, from).expect("echo send");
                    echoes.lock().expect("lock").push(echo);
                    echo_count.fetch_add(1, Ordering::SeqCst);
                }
            }
        })
    };

    // Host reader.
    let host_rx = Receiver {
        arrivals: Arc::new(Mutex::new(Vec::new())),
        count: Arc::new(AtomicU64::new(0)),
    };
    let host_reader = host.try_clone().expect("clone host socket");
    let host_thread = {
        let arrivals = Arc::clone(&host_rx.arrivals);
        let count = Arc::clone(&host_rx.count);
        let stopped = Arc::clone(&stopped);
        let quit = Arc::clone(&quit);
        std::thread::spawn(move || {
            let mut buf = [0u8; 4096];
            while !quit.load(Ordering::SeqCst) {
                let Ok((len, _)) = host_reader.recv_from(&mut buf) else {
                    continue;
                };
                let after_stop = stopped.load(Ordering::SeqCst);
                arrivals.lock().expect("lock").push(Arrival {
                    bytes: buf[..len].to_vec(),
                    at_ns: now_ns(),
                    after_stop,
                });
                count.fetch_add(1, Ordering::SeqCst);
            }
        })
    };

    let snap = |d: Direction| *stats.snapshot().direction(d);
    let mut sent = Vec::with_capacity(n as usize);
    let w = pacing.window;
    for i in 0..n {
        wait_until("the chain to catch up", || {
            let tb = snap(Direction::ToBoard);
            let th = snap(Direction::ToHost);
            let board_seen = board_rx.count.load(Ordering::SeqCst);
            let host_seen = host_rx.count.load(Ordering::SeqCst);
            let echoed = echo_count.load(Ordering::SeqCst);
            tb.received + w > i
                && board_seen + w > tb.forwarded
                && th.received + w > echoed
                && host_seen + w > th.forwarded
        });
        let d = make_datagram(i, now_ns(), len_for(i));
        host.send_to(&d, relay_addr).expect("host send");
        sent.push(d);
        if !pacing.sleep_every_datagram.is_zero() {
            std::thread::sleep(pacing.sleep_every_datagram);
        }
    }
    // Settled: everything read by the relay and sent on (nothing owed, nothing queued or
    // held), everything sent read by the receivers, every board arrival echoed and read.
    // A datagram still held (its successor never came) or queued for long gets a tail
    // datagram after it, so no datagram relies on the flush at the stop: the tail is just
    // more data, logged and checked like the rest.
    let settled = |tb: &DirectionStats, th: &DirectionStats, sent: u64| {
        let board_seen = board_rx.count.load(Ordering::SeqCst);
        let host_seen = host_rx.count.load(Ordering::SeqCst);
        let echoed = echo_count.load(Ordering::SeqCst);
        tb.received == sent
            && owed(tb) == 0
            && owed(th) == 0
            && tb.pending == 0
            && th.pending == 0
            && board_seen == tb.forwarded
            && echoed == board_seen
            && th.received == echoed
            && host_seen == th.forwarded
    };
    let t_settle = Instant::now();
    let mut last_change = Instant::now();
    let mut last = (snap(Direction::ToBoard), snap(Direction::ToHost));
    loop {
        let now = (snap(Direction::ToBoard), snap(Direction::ToHost));
        if settled(&now.0, &now.1, sent.len() as u64) {
            break;
        }
        assert!(t_settle.elapsed() < PATIENCE, "timed out settling: {now:?}");
        if now != last {
            last = now;
            last_change = Instant::now();
        } else if (now.0.pending > 0 || now.1.pending > 0) && last_change.elapsed() > TAIL_AFTER {
            let i = sent.len() as u64;
            let d = make_datagram(i, now_ns(), len_for(i));
            host.send_to(&d, relay_addr).expect("host send");
            sent.push(d);
            last_change = Instant::now();
        }
        std::thread::sleep(Duration::from_micros(50));
    }
    stopped.store(true, Ordering::SeqCst);
    let outcome = handle.stop_and_join().expect("relay ends cleanly");
    let tb = outcome.stats.to_board;
    let th = outcome.stats.to_host;
    // Settled before the stop: the flush had nothing to send.
    assert_eq!(board_rx.count.load(Ordering::SeqCst), tb.forwarded);
    assert_eq!(host_rx.count.load(Ordering::SeqCst), th.forwarded);
    // A little longer: nothing more may arrive (checked by the callers).
    std::thread::sleep(Duration::from_millis(20));
    quit.store(true, Ordering::SeqCst);
    board_thread.join().expect("board thread");
    host_thread.join().expect("host thread");
    let take = |m: Arc<Mutex<Vec<Arrival>>>| std::mem::take(&mut *m.lock().expect("lock"));
    let to_host_sent = std::mem::take(&mut *echoes.lock().expect("lock"));
    RunResult {
        outcome,
        to_board_sent: sent,
        to_board_arrivals: take(board_rx.arrivals),
        to_host_sent,
        to_host_arrivals: take(host_rx.arrivals),
    }
}

/// Checks, for both directions, that the receivers saw exactly what the event log says
/// was injected, and that the counters equal the log.
pub fn assert_observed_equals_injected(r: &RunResult) {
    let events = &r.outcome.events;
    assert_eq!(r.outcome.stats.events_lost, 0);
    for (direction, sent, arrivals) in [
        (Direction::ToBoard, &r.to_board_sent, &r.to_board_arrivals),
        (Direction::ToHost, &r.to_host_sent, &r.to_host_arrivals),
    ] {
        let s = r.outcome.stats.direction(direction);
        assert_conservation(s, &format!("{direction:?}"));
        assert_eq!(s.received, sent.len() as u64, "{direction:?}: all read");
        assert!(s.received >= 1000, "{direction:?}: enough datagrams");
        assert_eq!(
            counts_from_stats(s),
            counts_from_log(events, direction),
            "{direction:?}: counters equal the event log"
        );
        assert_eq!(s.queue_overflow, 0);
        assert_eq!(s.hold_timeouts, 0);
        assert_eq!(s.send_errors, 0);
        assert_eq!(
            arrivals.len() as u64,
            s.forwarded,
            "{direction:?}: arrivals"
        );
        let seen = observe(sent, arrivals);
        let want = injected(events, direction);
        assert_eq!(seen.unknown, 0, "{direction:?}: no unknown index");
        assert!(seen.more_than_twice.is_empty());
        assert_eq!(
            seen.missing, want.missing,
            "{direction:?}: missing == dropped"
        );
        assert_eq!(
            seen.duplicated, want.duplicated,
            "{direction:?}: seen twice == duplicated"
        );
        assert_eq!(
            seen.reordered, want.reordered,
            "{direction:?}: out of order == reordered"
        );
        assert_eq!(
            seen.corrupted, want.corrupted,
            "{direction:?}: bad CRC (and the flipped bit) == corrupted"
        );
    }
}
