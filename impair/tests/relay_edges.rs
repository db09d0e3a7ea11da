//! The relay's edges: a full delay queue, the max duration, datagrams before any host peer
//! or from a foreign address, oversize datagrams, the stats JSON, and no heap allocation
//! per datagram in the steady state.

mod common;

use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use rsm_alloc_counter::{CountingAllocator, close_window, open_window, watched};
use rsm_impair::{
    DirectionFilter, ImpairSettings, Impairment, MAX_DATAGRAM, Relay, RelayConfig, Stats,
};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

fn loopback() -> SocketAddr {
    "127.0.0.1:0".parse().expect("address")
}

fn board() -> UdpSocket {
    let s = UdpSocket::bind(loopback()).expect("bind");
    s.set_read_timeout(Some(Duration::from_millis(500)))
        .expect("timeout");
    s
}

fn wait_for(what: &str, relay: &rsm_impair::RelayHandle, cond: impl Fn(&Stats) -> bool) {
    let t0 = Instant::now();
    while !cond(&relay.stats()) {
        assert!(t0.elapsed() < Duration::from_secs(20), "timed out: {what}");
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// With 4 queue slots and a 10 s delay on every datagram, 10 datagrams: the first 4 are
/// queued, the other 6 are lost to overflow (counted and logged), and the stop flushes the
/// 4 at once, in order.
#[test]
fn full_delay_queue_overflows_counted_and_stop_flushes() {
    let b = board();
    let mut s = ImpairSettings::uniform(
        1,
        Impairment {
            delay: 1.0,
            delay_ns: 10_000_000_000,
            ..Impairment::NONE
        },
        DirectionFilter::ToBoard,
    );
    s.queue_capacity = 4;
    let mut config = RelayConfig::new(loopback(), b.local_addr().expect("addr"), s);
    config.event_log_capacity = 100;
    let relay = Relay::bind(config).expect("bind");
    let listen = relay.listen_addr().expect("addr");
    let handle = relay.spawn().expect("spawn");
    let host = UdpSocket::bind(loopback()).expect("bind");
    for i in 0..10u8 {
        host.send_to(&[i; 16], listen).expect("send");
    }
    wait_for("10 read", &handle, |s| s.to_board.received == 10);
    let live = handle.stats().to_board;
    assert_eq!(
        (
            live.delayed,
            live.queue_overflow,
            live.pending,
            live.forwarded
        ),
        (4, 6, 4, 0)
    );
    let t_stop = Instant::now();
    let out = handle.stop_and_join().expect("stops");
    let stopped_in = t_stop.elapsed();
    let s = out.stats.to_board;
    assert_eq!(
        (s.delayed, s.queue_overflow, s.pending, s.forwarded),
        (4, 6, 0, 4)
    );
    common::assert_conservation(&s, "to_board");
    let overflowed: Vec<u64> = out
        .events
        .iter()
        .filter(|e| e.queue_overflow)
        .map(|e| e.index)
        .collect();
    assert_eq!(overflowed, [4, 5, 6, 7, 8, 9]);
    let mut buf = [0u8; 64];
    for i in 0..4u8 {
        let (n, _) = b.recv_from(&mut buf).expect("flushed datagram");
        assert_eq!(&buf[..n], &[i; 16]);
    }
    // Flushed at the stop, not after the 10 s delay.
    assert!(stopped_in < Duration::from_secs(5), "{stopped_in:?}");
}

/// A max duration ends the relay by itself, no earlier than asked.
#[test]
fn max_duration_ends_the_relay() {
    let b = board();
    let mut config = RelayConfig::new(
        loopback(),
        b.local_addr().expect("addr"),
        ImpairSettings::default(),
    );
    config.max_duration = Some(Duration::from_millis(150));
    let t0 = Instant::now();
    let out = Relay::bind(config).expect("bind").run().expect("runs");
    let took = t0.elapsed();
    assert!(took >= Duration::from_millis(150), "{took:?}");
    assert!(out.stats.elapsed_s >= 0.15, "{}", out.stats.elapsed_s);
}

/// Board datagrams before any host peer are discarded as `no_peer`, datagrams to the board
/// socket from another address as `foreign`, oversize ones as `oversize`, none of them
/// indexed; after the host speaks, board datagrams reach it. The stats JSON round-trips.
#[test]
fn no_peer_foreign_and_oversize_are_counted_not_indexed() {
    let b = board();
    let mut config = RelayConfig::new(
        loopback(),
        b.local_addr().expect("addr"),
        ImpairSettings::default(),
    );
    config.event_log_capacity = 100;
    let relay = Relay::bind(config).expect("bind");
    let listen = relay.listen_addr().expect("addr");
    let upstream_port = relay.upstream_addr().expect("addr").port();
    let upstream: SocketAddr = format!("127.0.0.1:{upstream_port}").parse().expect("addr");
    let handle = relay.spawn().expect("spawn");

    b.send_to(b"early", upstream).expect("send");
    wait_for("no_peer", &handle, |s| s.no_peer == 1);
    let stranger = UdpSocket::bind(loopback()).expect("bind");
    stranger.send_to(b"who", upstream).expect("send");
    wait_for("foreign", &handle, |s| s.foreign == 1);

    let host = UdpSocket::bind(loopback()).expect("bind");
    host.set_read_timeout(Some(Duration::from_millis(500)))
        .expect("timeout");
    host.send_to(&vec![1u8; MAX_DATAGRAM + 1], listen)
        .expect("send");
    host.send_to(&vec![2u8; MAX_DATAGRAM], listen)
        .expect("send");
    let mut buf = vec![0u8; 4096];
    let (n, from) = b.recv_from(&mut buf).expect("the maximal datagram passes");
    assert_eq!(n, MAX_DATAGRAM);
    assert!(buf[..n].iter().all(|&x| x == 2));
    b.send_to(b"reply", from).expect("send");
    let (n, _) = host.recv_from(&mut buf).expect("reply reaches the host");
    assert_eq!(&buf[..n], b"reply");

    let out = handle.stop_and_join().expect("stops");
    let s = out.stats;
    assert_eq!((s.no_peer, s.foreign), (1, 1));
    assert_eq!(s.to_board.oversize, 1);
    assert_eq!((s.to_board.received, s.to_board.forwarded), (1, 1));
    assert_eq!((s.to_host.received, s.to_host.forwarded), (1, 1));
    assert_eq!(out.events.len(), 2);
    let back: Stats = serde_json::from_str(&s.to_json()).expect("stats JSON parses");
    assert_eq!(back, s);
}

/// Steady state with every impairment on: the relay thread allocates nothing while 1500
/// datagrams each way pass (after a warm-up of 300), with the event log on.
#[test]
fn no_heap_allocation_per_datagram() {
    let b = board();
    let b_addr = b.local_addr().expect("addr");
    let imp = Impairment {
        drop: 0.1,
        duplicate: 0.1,
        reorder: 0.1,
        delay: 0.2,
        delay_ns: 100_000,
        jitter_ns: 200_000,
        corrupt: 0.1,
    };
    let mut s = ImpairSettings::uniform(77, imp, DirectionFilter::Both);
    s.hold_timeout_ns = 1_000_000;
    let mut config = RelayConfig::new(loopback(), b_addr, s);
    config.event_log_capacity = 10_000;
    let relay = Relay::bind(config).expect("bind");
    let listen = relay.listen_addr().expect("addr");
    let stop = relay.stop_flag();
    let stats = relay.shared_stats();
    let relay_thread = std::thread::spawn(move || watched(move || relay.run()));

    // The board echoes everything.
    let echo = std::thread::spawn(move || {
        let mut buf = [0u8; 4096];
        let mut n = 0u64;
        while let Ok((len, from)) = b.recv_from(&mut buf) {
            if b.send_to(&buf[..len], from).is_err() {
                break;
            }
            n += 1;
        }
        n
    });
    let host = UdpSocket::bind(loopback()).expect("bind");
    host.set_nonblocking(true).expect("nonblocking");
    let mut sink = [0u8; 4096];
    let mut send_batch = |from: u64, to: u64| {
        for i in from..to {
            let d = common::make_datagram(i, 0, common::len_for(i));
            host.send_to(&d, listen).expect("send");
            // Keep the chain shallow and drain the echoes.
            let t0 = Instant::now();
            while stats.snapshot().to_board.received <= i {
                assert!(t0.elapsed() < Duration::from_secs(20), "relay stalled");
                std::thread::yield_now();
            }
            while host.recv_from(&mut sink).is_ok() {}
        }
    };
    send_batch(0, 300);
    open_window();
    send_batch(300, 1800);
    std::thread::sleep(Duration::from_millis(5));
    close_window();
    stop.store(true, std::sync::atomic::Ordering::SeqCst);
    let (outcome, allocations) = relay_thread.join().expect("relay thread");
    let outcome = outcome.expect("relay ran");
    let _ = echo.join();
    let s = outcome.stats;
    assert_eq!(s.to_board.received, 1800);
    assert!(s.to_host.received > 1000, "{s:?}");
    assert!(s.to_board.delayed > 0 && s.to_host.reordered > 0 && s.to_host.corrupted > 0);
    assert_eq!(
        allocations.count(),
        0,
        "allocations in the steady state: {:?}",
        allocations.outside(&[])
    );
}
