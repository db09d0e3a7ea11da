//! `run_cli` runs until SIGTERM, then returns (and writes) the final stats and event log.
//! Its own test binary: it sends SIGTERM to its own process.

use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use clap::Parser;
use rsm_impair::{Event, ImpairArgs, Stats, install_stop_signals, run_cli};

/// A free loopback port (bound, read, released).
fn free_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .map(|a| a.port())
        .expect("ephemeral port")
}

/// With `--drop 1 --direction to-host`, host datagrams pass and board replies are all
/// dropped; SIGTERM stops the relay, and stdout's stats, the `--stats` file and the
/// `--events` log agree with what was sent.
#[test]
fn run_cli_stops_on_sigterm_and_writes_stats() {
    // Installed first, so the SIGTERM below can never kill the test process.
    install_stop_signals().expect("handlers");
    let board = UdpSocket::bind("127.0.0.1:0").expect("bind");
    board
        .set_read_timeout(Some(Duration::from_millis(20)))
        .expect("timeout");
    let listen: SocketAddr = format!("127.0.0.1:{}", free_port()).parse().expect("addr");
    let dir = std::env::temp_dir().join(format!("rsm-impair-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let stats_path = dir.join("stats.json");
    let events_path = dir.join("events.jsonl");
    let args = ImpairArgs::try_parse_from([
        "impair",
        "--listen",
        &listen.to_string(),
        "--forward",
        &board.local_addr().expect("addr").to_string(),
        "--drop",
        "1",
        "--direction",
        "to-host",
        "--seed",
        "5",
        "--stats",
        &stats_path.to_string_lossy(),
        "--events",
        &events_path.to_string_lossy(),
    ])
    .expect("parses");
    let cli = std::thread::spawn(move || run_cli(args));

    let host = UdpSocket::bind("127.0.0.1:0").expect("bind");
    let mut buf = [0u8; 64];
    // Until the relay is up, datagrams are lost: resend until the board sees one.
    let t0 = Instant::now();
    let mut sent = 0u64;
    loop {
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "relay never came up"
        );
        host.send_to(b"probe", listen).expect("send");
        sent += 1;
        if let Ok((n, from)) = board.recv_from(&mut buf) {
            assert_eq!(&buf[..n], b"probe");
            board.send_to(b"reply", from).expect("send");
            break;
        }
    }
    // Let the relay read the reply, then stop it the way a user would.
    std::thread::sleep(Duration::from_millis(50));
    // SAFETY: raising a signal whose handler is installed (above).
    let rc = unsafe { libc::raise(libc::SIGTERM) };
    assert_eq!(rc, 0);
    let t_signal = Instant::now();
    while !cli.is_finished() {
        assert!(
            t_signal.elapsed() < Duration::from_secs(20),
            "run_cli did not stop on SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    let stats: Stats = cli
        .join()
        .expect("cli thread")
        .expect("run_cli ends cleanly");
    assert!(stats.to_board.received >= 1 && stats.to_board.received <= sent);
    assert_eq!(stats.to_board.forwarded, stats.to_board.received);
    assert_eq!(stats.to_host.received, 1);
    assert_eq!(stats.to_host.dropped, 1);
    assert_eq!(stats.to_host.forwarded, 0);
    assert_eq!(stats.seed, 5);

    let file: Stats =
        serde_json::from_str(&std::fs::read_to_string(&stats_path).expect("stats file"))
            .expect("stats JSON");
    assert_eq!(file, stats);
    let events: Vec<Event> = std::fs::read_to_string(&events_path)
        .expect("events file")
        .lines()
        .map(|l| serde_json::from_str(l).expect("event JSON"))
        .collect();
    assert_eq!(
        events.len() as u64,
        stats.to_board.received + stats.to_host.received
    );
    assert_eq!(events.iter().filter(|e| e.dropped).count(), 1);
    std::fs::remove_dir_all(&dir).expect("cleanup");
}
