//! Issue 11, faults of the wire:
//! - `kill -9` of the bridge mid-run: the local `io-endpoint` reaches its safe state on its
//!   own, within `run.max_consecutive_misses` (its watchdog) plus 2 periods of the last ACT,
//!   and reports it; the recording stays readable and the next run starts clean;
//! - `kill -9` of a (remote) endpoint: the bridge stops within 100 ms naming the board's
//!   address; the recording stays readable and the next run starts clean;
//! - SIGSTOP of a (remote) endpoint: a silent board, no ICMP either; the bridge stops after
//!   its silence limit (50 ms) and within 100 ms, naming the board's address;
//! - a board that speaks another protocol version: the bridge exits with code 2 naming both
//!   versions;
//! - a board that sends, beside each valid MEAS, frames with a wrong magic, a short, a long
//!   and a truncated datagram, a MEAS of another protocol version, a bad CRC and a frame of
//!   an older session: each is counted in its class and dropped, and the run completes;
//!   never a panic.

mod hil_support;

use std::net::UdpSocket;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use rsm_ipc::Measurement;
use rsm_recordings::read_recording;
use rsm_wire::{Frame, Header, HelloAck, Meas, NO_PERIOD, Payload, hello_options};

/// `run.max_consecutive_misses` of the default configuration.
const MAX_CONSECUTIVE_MISSES: u64 = 10;
/// One realtime run at a time: the tests would otherwise share the 2 CPUs.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// A long realtime bridge run (PI, 60 s) with a local endpoint, recording to `run.mcap`.
fn spawn_bridge_run(
    dir: &std::path::Path,
    extra: &[&str],
) -> (std::process::Child, std::path::PathBuf) {
    let record = dir.join("run.mcap");
    let mut args = vec![
        "--mode",
        "realtime",
        "--plant",
        "bridge",
        "--controller",
        "pi",
        "--duration",
        "60",
        "--record",
        record.to_str().expect("utf-8 path"),
        "--json",
    ];
    args.extend_from_slice(extra);
    (hil_support::spawn_run(&args), record)
}

/// A short lockstep bridge run that must succeed (the next run after a crash).
fn next_run_is_clean(dir: &std::path::Path) {
    let record = dir.join("next.mcap");
    let output = hil_support::run(&[
        "--mode",
        "lockstep",
        "--plant",
        "bridge",
        "--controller",
        "pi",
        "--duration",
        "0.05",
        "--record",
        record.to_str().expect("utf-8 path"),
        "--json",
    ]);
    assert!(
        output.status.success(),
        "the next run fails: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    let summary = hil_support::summary(&output);
    assert_eq!(summary["cycles"].as_u64(), Some(200), "{summary}");
}

fn assert_recording_readable(record: &std::path::Path) {
    let recording = read_recording(record).expect("the recording is readable");
    assert!(recording.integrity.complete, "{:?}", recording.integrity);
    let measurements: Vec<Measurement> = recording.samples().collect();
    assert!(
        measurements.len() > 100,
        "{} measurements",
        measurements.len()
    );
    assert!(
        measurements
            .iter()
            .enumerate()
            .all(|(i, m)| m.seq == i as u64),
        "the measurements are complete up to the failure"
    );
}

#[test]
fn killing_the_bridge_puts_the_endpoint_in_its_safe_state_within_its_watchdog() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = hil_support::scratch_dir("kill-bridge");
    let (launcher, record) = spawn_bridge_run(&dir, &[]);
    let wait = Duration::from_secs(60);
    let bridge = hil_support::wait_for_child(launcher.id(), "bridge", wait).expect("bridge runs");
    assert!(
        hil_support::wait_for_file(&record, 20_000, wait),
        "the recording gets data"
    );
    hil_support::send_signal(bridge, libc::SIGKILL);
    let output = launcher.wait_with_output().expect("launcher");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success());
    assert!(
        stderr.contains("the bridge process") && stderr.contains("killed by signal 9"),
        "stderr names the bridge: {stderr}"
    );
    // "io-endpoint: safe state from period K: N periods after the last ACT (period L), ..."
    let line = stderr
        .lines()
        .find(|l| l.starts_with("io-endpoint: safe state from period"))
        .unwrap_or_else(|| panic!("the endpoint reports its safe state: {stderr}"));
    let periods: u64 = line
        .split(": ")
        .nth(2)
        .and_then(|rest| rest.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("periods in {line}"));
    assert!(
        periods <= MAX_CONSECUTIVE_MISSES + 2,
        "safe state {periods} periods after the last ACT: {line}"
    );
    assert!(
        stderr.contains("io-endpoint process") || stderr.contains("io-endpoint exit code 3"),
        "the endpoint stopped in its safe state (exit code 3): {stderr}"
    );
    assert_recording_readable(&record);
    next_run_is_clean(&dir);
}

/// A realtime bridge run against an `io-endpoint` the test starts itself (a remote board to
/// the launcher), once the recording has data: (scratch dir, the endpoint's address, the
/// endpoint, the launcher, the recording).
fn remote_bridge_run(
    name: &str,
) -> (
    std::path::PathBuf,
    String,
    std::process::Child,
    std::process::Child,
    std::path::PathBuf,
) {
    let dir = hil_support::scratch_dir(name);
    let port = UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .map(|a| a.port())
        .expect("a free port");
    let address = format!("127.0.0.1:{port}");
    let endpoint = Command::new(env!("CARGO_BIN_EXE_rsm-hil"))
        .args(["io-endpoint", "--config"])
        .arg(hil_support::default_config())
        .args(["--run-id", name, "--listen", &address])
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("io-endpoint");
    let (launcher, record) = spawn_bridge_run(&dir, &["--endpoint", &address]);
    assert!(
        hil_support::wait_for_file(&record, 20_000, Duration::from_secs(60)),
        "the recording gets data"
    );
    (dir, address, endpoint, launcher, record)
}

/// The bridge's "fell silent: no frame for X ms" of `stderr`, which must name `address`.
fn silence_ms(stderr: &str, address: &str) -> f64 {
    assert!(
        stderr.contains(&format!("the board at {address} fell silent")),
        "the bridge names the endpoint: {stderr}"
    );
    stderr
        .split("no frame for ")
        .nth(1)
        .and_then(|rest| rest.split(" ms").next())
        .and_then(|ms| ms.parse().ok())
        .unwrap_or_else(|| panic!("silence in ms: {stderr}"))
}

#[test]
fn killing_a_remote_endpoint_stops_the_bridge_within_100_ms_naming_it() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (dir, address, mut endpoint, launcher, record) = remote_bridge_run("kill-endpoint");
    let killed = Instant::now();
    hil_support::send_signal(i32::try_from(endpoint.id()).expect("pid"), libc::SIGKILL);
    let _ = endpoint.wait();
    let output = launcher.wait_with_output().expect("launcher");
    let elapsed = killed.elapsed();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success());
    // A dead board sends nothing more: the bridge's silence limit (50 ms) catches it, or
    // sooner the port-unreachable answer of the board's host to a last ACT.
    let silent_ms = silence_ms(&stderr, &address);
    assert!(silent_ms < 100.0, "the bridge waited {silent_ms} ms");
    assert!(
        stderr.contains("the bridge process") && stderr.contains("exit code 1"),
        "the run fails naming the bridge: {stderr}"
    );
    eprintln!(
        "bridge stopped {silent_ms} ms after the last frame; run ended {elapsed:?} after the kill"
    );
    assert_recording_readable(&record);
    next_run_is_clean(&dir);
}

#[test]
fn a_stalled_board_stops_the_bridge_after_its_silence_periods() {
    // `run.bridge.silence_periods` default: 200 periods = 50 ms at 4 kHz.
    const SILENCE_MS: f64 = 50.0;
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (_dir, address, mut endpoint, launcher, record) = remote_bridge_run("stall-endpoint");
    // A stalled board sends nothing and answers nothing (no ICMP either): only the
    // bridge's silence limit can catch it.
    let pid = i32::try_from(endpoint.id()).expect("pid");
    hil_support::send_signal(pid, libc::SIGSTOP);
    let output = launcher.wait_with_output().expect("launcher");
    hil_support::send_signal(pid, libc::SIGKILL);
    let _ = endpoint.wait();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success());
    let silent_ms = silence_ms(&stderr, &address);
    assert!(
        (SILENCE_MS..100.0).contains(&silent_ms),
        "the bridge gave the board up after {silent_ms} ms (limit {SILENCE_MS} ms)"
    );
    assert_recording_readable(&record);
}

/// A fake board: answers the HELLO with `ack_version` in its header, then (if it accepts
/// the session) serves `periods` lockstep periods of a motionless machine, sending junk of
/// every class before each valid MEAS.
fn fake_board(socket: UdpSocket, ack_version: u16, periods: u64) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        socket
            .set_read_timeout(Some(Duration::from_secs(20)))
            .expect("timeout");
        let mut buf = [0_u8; 2048];
        let mut out = [0_u8; 2048];
        let session = 0x5e55_1010_u64;
        let (hello_header, peer) = loop {
            let Ok((n, peer)) = socket.recv_from(&mut buf) else {
                return;
            };
            if let Ok(Frame {
                header,
                payload: Payload::Hello(_),
            }) = rsm_wire::decode(&buf[..n])
            {
                break (header, peer);
            }
        };
        let ack = Frame {
            header: Header {
                session_id: session,
                period: NO_PERIOD,
                send_ns: 1,
            },
            payload: Payload::HelloAck(HelloAck {
                period_ns: 250_000,
                capabilities: rsm_wire::capabilities::LOCKSTEP,
                host_nonce: hello_header.session_id,
                max_consecutive_misses: 10,
                watchdog_periods: 40,
                options: hello_options::LOCKSTEP,
                board_name: HelloAck::name_field("fake board"),
                ..HelloAck::default()
            }),
        };
        let n = ack.encode(&mut out).expect("encode");
        if ack_version != rsm_wire::VERSION {
            out[4..6].copy_from_slice(&ack_version.to_le_bytes());
            let crc = rsm_wire::crc32(&out[..n - 4]);
            out[n - 4..n].copy_from_slice(&crc.to_le_bytes());
        }
        socket.send_to(&out[..n], peer).expect("send ack");
        if ack_version != rsm_wire::VERSION {
            return;
        }
        for k in 0..=periods {
            let meas = Frame {
                header: Header {
                    session_id: session,
                    period: k,
                    send_ns: 1_000 + k,
                },
                payload: Payload::Meas(Meas {
                    t_sample_ns: k * 250_000,
                    omega_m_rad_s: 157.0,
                    u_dc_v: 556.0,
                    applied_period: k.checked_sub(1).unwrap_or(NO_PERIOD),
                    last_act_period: k.checked_sub(1).unwrap_or(NO_PERIOD),
                    last_act_rx_ns: 1_000 + k,
                    ..Meas::default()
                }),
            };
            let n = meas.encode(&mut out).expect("encode");
            let valid = out[..n].to_vec();
            // Junk of every class, each once per period; all but the bad-CRC one carry a
            // valid CRC over their own bytes, so each is caught by its own check.
            let with_crc = |mut bytes: Vec<u8>| {
                let len = bytes.len();
                if len >= 4 {
                    let crc = rsm_wire::crc32(&bytes[..len - 4]);
                    bytes[len - 4..].copy_from_slice(&crc.to_le_bytes());
                }
                bytes
            };
            let mut magic = valid.clone();
            magic[0] = b'X';
            let magic = with_crc(magic);
            let mut version = valid.clone();
            version[4..6].copy_from_slice(&2_u16.to_le_bytes());
            let version = with_crc(version);
            let mut crc = valid.clone();
            crc[20] ^= 0x01;
            let mut long = valid.clone();
            long.extend_from_slice(&[0; 8]);
            let long = with_crc(long);
            let truncated = with_crc(valid[..n / 2].to_vec());
            let short = valid[..10].to_vec();
            let mut old = meas;
            old.header.session_id = session - 1;
            let mut old_bytes = [0_u8; 2048];
            let m = old.encode(&mut old_bytes).expect("encode");
            let old = old_bytes[..m].to_vec();
            for junk in [&magic, &version, &crc, &long, &truncated, &short, &old] {
                socket.send_to(junk, peer).expect("send junk");
            }
            socket.send_to(&valid, peer).expect("send meas");
            if k == periods {
                break;
            }
            // Wait for ACT k.
            loop {
                let Ok((n, _)) = socket.recv_from(&mut buf) else {
                    return;
                };
                if let Ok(Frame {
                    header,
                    payload: Payload::Act(_),
                }) = rsm_wire::decode(&buf[..n])
                    && header.period == k
                {
                    break;
                }
            }
        }
    })
}

#[test]
fn a_board_of_another_protocol_version_stops_the_bridge_with_code_2_naming_both() {
    let socket = UdpSocket::bind("127.0.0.1:0").expect("socket");
    let address = socket.local_addr().expect("address").to_string();
    let board = fake_board(socket, 2, 0);
    let output = hil_support::run(&[
        "--mode",
        "lockstep",
        "--plant",
        "bridge",
        "--endpoint",
        &address,
        "--controller",
        "pi",
        "--duration",
        "0.01",
        "--record",
        "/dev/null",
    ]);
    let _ = board.join();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success());
    assert!(
        stderr.contains(&format!(
            "the board at {address} speaks wire protocol version 2, this bridge speaks version 1"
        )),
        "names both versions: {stderr}"
    );
    assert!(
        stderr.contains("the bridge process") && stderr.contains("exit code 2"),
        "the bridge exits with code 2: {stderr}"
    );
}

#[test]
fn malformed_and_foreign_frames_are_counted_by_class_and_never_applied() {
    const PERIODS: u64 = 200;
    let dir = hil_support::scratch_dir("junk-frames");
    let socket = UdpSocket::bind("127.0.0.1:0").expect("socket");
    let address = socket.local_addr().expect("address").to_string();
    let board = fake_board(socket, rsm_wire::VERSION, PERIODS);
    let record = dir.join("junk.mcap");
    let output = hil_support::run(&[
        "--mode",
        "lockstep",
        "--plant",
        "bridge",
        "--endpoint",
        &address,
        "--controller",
        "pi",
        "--duration",
        "0.05",
        "--record",
        record.to_str().expect("utf-8 path"),
        "--json",
    ]);
    let _ = board.join();
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let summary = hil_support::summary(&output);
    let wire = &summary["wire"];
    let count = |key: &str| wire[key].as_u64().unwrap_or(u64::MAX);
    let sent = PERIODS + 1;
    assert_eq!(summary["cycles"].as_u64(), Some(PERIODS), "{summary}");
    assert_eq!(count("meas_received"), sent, "{wire}");
    assert_eq!(count("frames_bad_crc"), sent, "{wire}");
    // wrong magic, another version, long, truncated, short
    assert_eq!(count("frames_malformed"), 5 * sent, "{wire}");
    assert_eq!(count("frames_wrong_session"), sent, "{wire}");
    assert_eq!(count("frames_lost"), 0, "{wire}");
    assert_eq!(count("frames_duplicated"), 0, "{wire}");
    assert_eq!(count("acts_sent"), PERIODS, "{wire}");
    // Nothing but the valid MEAS reached the controller: every measurement is the fake
    // board's motionless machine, once per period, in order.
    let recording = read_recording(&record).expect("recording");
    let measurements: Vec<Measurement> = recording.samples().collect();
    assert_eq!(measurements.len() as u64, PERIODS);
    for (k, m) in measurements.iter().enumerate() {
        assert_eq!(m.seq, k as u64);
        assert_eq!(m.t_sample_ns, k as u64 * 250_000);
        assert_eq!(
            (m.omega_m_rad_s, m.u_dc_v, m.i_abc_a),
            (157.0, 556.0, [0.0; 3])
        );
    }
    // A board without truth: none is published, and the run did not wait for a truth
    // subscriber.
    assert_eq!(recording.samples::<rsm_ipc::PlantTruth>().count(), 0);
}
