//! The spec is implementable outside this code base: `wire/c/board_stub.c`, built on the
//! C99 header `wire/c/rsm_wire.h` with the system C compiler (`$CC` or `cc`,
//! `-std=c99 -Wall -Wextra -Werror -O2`), against this crate:
//!
//! 1. C-encoded frames of every kind are byte-identical to the Rust encoding of the same
//!    values (and decode in Rust);
//! 2. Rust-encoded frames of every kind (the golden ones and 300 with random field bits)
//!    decode in C to the same fields (printed as bits) and re-encode in C to the same
//!    bytes; malformed datagrams of every class get the same error in C as in Rust;
//! 3. a UDP session on 127.0.0.1: HELLO, 300 lockstep periods of MEAS/ACT, BYE, with zero
//!    bad frames on both sides, the C board's RL load currents equal bit for bit to the
//!    same model computed here, and a C board that refuses another protocol version.
//!
//! Skips (printing why) only if no C compiler runs.

mod common;

use std::io::{BufRead, BufReader, Read, Write};
use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use common::{encode, golden_frames, reseal};
use rsm_test_support::SplitMix64;
use rsm_wire::{
    Act, Frame, Header, Hello, HelloAck, Kind, MAX_FRAME_LEN, Meas, MissPolicy, Payload, Received,
    Rx, RxTracker, Timestamps, WireError, bye_reason, decode, hello_options,
};

type TestResult = Result<(), Box<dyn std::error::Error>>;

/// Compiles the stub once per test into its own temporary directory; `None` (after
/// printing why) if there is no C compiler.
/// The compiled stub in its temporary directory, removed when the test ends.
struct Built {
    dir: PathBuf,
    exe: PathBuf,
}

impl Drop for Built {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

fn build_stub(tag: &str) -> Result<Option<Built>, Box<dyn std::error::Error>> {
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".to_owned());
    if Command::new(&cc)
        .arg("--version")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .map(|s| !s.success())
        .unwrap_or(true)
    {
        println!("SKIPPED: no C compiler ({cc:?} does not run); set CC to test the C side");
        return Ok(None);
    }
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("c");
    let dir = std::env::temp_dir().join(format!("rsm-wire-c-{}-{tag}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let built = Built {
        exe: dir.join("board_stub"),
        dir,
    };
    let exe = &built.exe;
    let out = Command::new(&cc)
        .args(["-std=c99", "-Wall", "-Wextra", "-Werror", "-O2", "-I"])
        .arg(&src)
        .arg(src.join("board_stub.c"))
        .arg("-o")
        .arg(exe)
        .output()?;
    assert!(
        out.status.success(),
        "{cc} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    Ok(Some(built))
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// The fields as `board_stub --decode` prints them (f64 as their bits).
fn dump(f: &Frame) -> String {
    let mut s = String::new();
    let mut u = |name: &str, v: u64| s.push_str(&format!(" {name}={v}"));
    u("kind", u64::from(f.kind().code()));
    u("session", f.header.session_id);
    u("period", f.header.period);
    u("send_ns", f.header.send_ns);
    fn fs(s: &mut String, name: &str, v: &[f64]) {
        for (i, x) in v.iter().enumerate() {
            s.push_str(&format!(" {name}{i}={:016x}", x.to_bits()));
        }
    }
    fn us(s: &mut String, name: &str, v: u64) {
        s.push_str(&format!(" {name}={v}"));
    }
    match &f.payload {
        Payload::Hello(b) => {
            us(&mut s, "period_ns", b.period_ns);
            us(&mut s, "max_misses", b.max_consecutive_misses.into());
            us(&mut s, "watchdog", b.watchdog_periods.into());
            us(&mut s, "policy", b.miss_policy as u64);
            us(&mut s, "options", b.options.into());
        }
        Payload::HelloAck(b) => {
            us(&mut s, "period_ns", b.period_ns);
            us(&mut s, "caps", b.capabilities);
            us(&mut s, "nonce", b.host_nonce);
            us(&mut s, "max_misses", b.max_consecutive_misses.into());
            us(&mut s, "watchdog", b.watchdog_periods.into());
            us(&mut s, "policy", b.miss_policy as u64);
            us(&mut s, "options", b.options.into());
            s.push_str(&format!(" name={}", hex(&b.board_name)));
        }
        Payload::Meas(b) => {
            us(&mut s, "t_sample_ns", b.t_sample_ns);
            fs(&mut s, "i", &b.i_abc_a);
            fs(&mut s, "theta", &[b.theta_m_rad]);
            fs(&mut s, "omega", &[b.omega_m_rad_s]);
            fs(&mut s, "udc", &[b.u_dc_v]);
            us(&mut s, "status", b.board_status);
            us(&mut s, "applied", b.applied_period);
            us(&mut s, "update_ns", b.update_ns);
            us(&mut s, "last_act", b.last_act_period);
            us(&mut s, "last_act_rx", b.last_act_rx_ns);
            us(&mut s, "late", b.acts_late.into());
            us(&mut s, "missing", b.acts_missing.into());
            us(&mut s, "consecutive", b.consecutive_misses.into());
            us(&mut s, "bad", b.frames_bad.into());
            us(&mut s, "truth", u64::from(b.truth.is_some()));
            if let Some(t) = &b.truth {
                fs(&mut s, "t_s", &[t.t_s]);
                fs(&mut s, "idq", &t.i_dq_a);
                fs(&mut s, "psi", &t.psi_dq_wb);
                fs(&mut s, "trsm", &[t.torque_rsm_nm]);
                fs(&mut s, "tload", &[t.torque_load_nm]);
                fs(&mut s, "tomega", &[t.omega_m_rad_s]);
                fs(&mut s, "ttheta", &[t.theta_m_rad]);
                fs(&mut s, "tudc", &[t.u_dc_v]);
                fs(&mut s, "uapp", &t.u_applied_dq_v);
            }
        }
        Payload::Act(b) => {
            fs(&mut s, "duty", &b.duty_abc);
            fs(&mut s, "uab", &b.u_alpha_beta_v);
            fs(&mut s, "speed_ref", &[b.speed_ref_rad_s]);
            fs(&mut s, "torque_ref", &[b.torque_ref_nm]);
            us(&mut s, "ctrl_status", b.controller_status);
            us(&mut s, "meas_send_ns", b.meas_send_ns);
            us(&mut s, "host_rx_ns", b.host_rx_ns);
        }
        Payload::Status(b) => {
            us(&mut s, "reason", b.reason.into());
            us(&mut s, "detail", b.detail.into());
            us(&mut s, "status", b.board_status);
            us(&mut s, "last_act", b.last_act_period);
            us(&mut s, "last_act_rx", b.last_act_rx_ns);
        }
        Payload::Bye(b) => {
            us(&mut s, "reason", b.reason.into());
            us(&mut s, "detail", b.detail.into());
        }
    }
    s
}

/// The C decoder's code for a Rust decoding error.
fn c_code(err: &WireError) -> i32 {
    match err {
        WireError::TooShort { .. } => -1,
        WireError::TooLong { .. } => -2,
        WireError::BadCrc { .. } => -3,
        WireError::BadMagic { .. } => -4,
        WireError::Version { .. } => -5,
        WireError::UnknownKind { .. } => -6,
        WireError::LengthMismatch { .. } => -7,
        WireError::ReservedFlags { .. } => -8,
        WireError::BadField { .. } => -9,
        WireError::BufferTooSmall { .. } => i32::MIN,
    }
}

/// Frames encoded in C are byte-identical to Rust's encoding of the same values.
#[test]
fn c_encodes_every_kind_as_rust_does() -> TestResult {
    let Some(stub) = build_stub("golden")? else {
        return Ok(());
    };
    let out = Command::new(&stub.exe).arg("--golden").output()?;
    assert!(out.status.success());
    let mut rest = &out.stdout[..];
    let mut c_frames = Vec::new();
    while rest.len() >= 4 {
        let n = u32::from_le_bytes([rest[0], rest[1], rest[2], rest[3]]) as usize;
        c_frames.push(rest[4..4 + n].to_vec());
        rest = &rest[4 + n..];
    }
    assert!(rest.is_empty());
    let rust = golden_frames();
    assert_eq!(c_frames.len(), rust.len());
    let mut kinds = Vec::new();
    for (c, r) in c_frames.iter().zip(&rust) {
        assert_eq!(hex(c), hex(&encode(r)), "{:?}", r.kind());
        let back = decode(c)?;
        assert_eq!(encode(&back), *c);
        kinds.push(back.kind());
    }
    for kind in Kind::ALL {
        assert!(kinds.contains(&kind), "{kind:?} not covered");
    }
    Ok(())
}

fn random_frame(g: &mut SplitMix64, i: usize) -> Frame {
    let header = Header {
        session_id: g.next_u64(),
        period: g.next_u64(),
        send_ns: g.next_u64(),
    };
    let payload = match i % 6 {
        0 => Payload::Hello(Hello {
            period_ns: g.next_u64(),
            max_consecutive_misses: g.next_u64() as u32,
            watchdog_periods: g.next_u64() as u32,
            miss_policy: if g.next_u64() & 1 == 0 {
                MissPolicy::Hold
            } else {
                MissPolicy::Zero
            },
            options: g.next_u64() as u32,
        }),
        1 => {
            let mut name = [0_u8; 32];
            for b in &mut name {
                *b = g.next_u64() as u8;
            }
            Payload::HelloAck(HelloAck {
                period_ns: g.next_u64(),
                capabilities: g.next_u64(),
                host_nonce: g.next_u64(),
                max_consecutive_misses: g.next_u64() as u32,
                watchdog_periods: g.next_u64() as u32,
                miss_policy: MissPolicy::Zero,
                options: g.next_u64() as u32,
                board_name: name,
            })
        }
        2 => Payload::Meas(Meas {
            t_sample_ns: g.next_u64(),
            i_abc_a: [g.any_f64(), g.any_f64(), g.any_f64()],
            theta_m_rad: g.any_f64(),
            omega_m_rad_s: g.any_f64(),
            u_dc_v: g.any_f64(),
            board_status: g.next_u64(),
            applied_period: g.next_u64(),
            update_ns: g.next_u64(),
            last_act_period: g.next_u64(),
            last_act_rx_ns: g.next_u64(),
            acts_late: g.next_u64() as u32,
            acts_missing: g.next_u64() as u32,
            consecutive_misses: g.next_u64() as u32,
            frames_bad: g.next_u64() as u32,
            truth: (g.next_u64() & 1 == 0).then(|| rsm_wire::Truth {
                t_s: g.any_f64(),
                i_dq_a: [g.any_f64(), g.any_f64()],
                psi_dq_wb: [g.any_f64(), g.any_f64()],
                torque_rsm_nm: g.any_f64(),
                torque_load_nm: g.any_f64(),
                omega_m_rad_s: g.any_f64(),
                theta_m_rad: g.any_f64(),
                u_dc_v: g.any_f64(),
                u_applied_dq_v: [g.any_f64(), g.any_f64()],
            }),
        }),
        3 => Payload::Act(Act {
            duty_abc: [g.any_f64(), g.any_f64(), g.any_f64()],
            u_alpha_beta_v: [g.any_f64(), g.any_f64()],
            speed_ref_rad_s: g.any_f64(),
            torque_ref_nm: g.any_f64(),
            controller_status: g.next_u64(),
            meas_send_ns: g.next_u64(),
            host_rx_ns: g.next_u64(),
        }),
        4 => Payload::Status(rsm_wire::Status {
            reason: g.next_u64() as u32,
            detail: g.next_u64() as u32,
            board_status: g.next_u64(),
            last_act_period: g.next_u64(),
            last_act_rx_ns: g.next_u64(),
        }),
        _ => Payload::Bye(rsm_wire::Bye {
            reason: g.next_u64() as u32,
            detail: g.next_u64() as u32,
        }),
    };
    Frame { header, payload }
}

/// One malformed datagram of every error class.
fn malformed() -> Vec<Vec<u8>> {
    let act = encode(&golden_frames()[4]);
    let meas = encode(&golden_frames()[2]);
    let hello = encode(&golden_frames()[0]);
    let sealed = |mut b: Vec<u8>, f: &dyn Fn(&mut Vec<u8>)| {
        f(&mut b);
        reseal(&mut b);
        b
    };
    vec![
        vec![],
        act[..43].to_vec(),
        vec![0_u8; 1473],
        {
            let mut b = act.clone();
            b[70] ^= 0x40;
            b
        },
        act[..100].to_vec(),
        {
            // Corruption of the magic, version and kind: still a bad CRC.
            let mut b = act.clone();
            b[1] ^= 0x01;
            b[5] ^= 0x01;
            b[6] ^= 0x03;
            b
        },
        sealed(act.clone(), &|b| b[0] = b'X'),
        sealed(act.clone(), &|b| b[4] = 2),
        sealed(act.clone(), &|b| b[6] = 7),
        sealed(act.clone(), &|b| b.push(0)),
        sealed(meas.clone(), &|b| b.truncate(200)),
        sealed(act.clone(), &|b| b[32] = 79),
        sealed(act.clone(), &|b| b[38] = 1),
        sealed(meas.clone(), &|b| b[36] = 2),
        sealed(meas.clone(), &|b| b[160] = 1),
        sealed(hello.clone(), &|b| b[56] = 2),
    ]
}

/// Rust-encoded frames decode in C to the same fields and re-encode to the same bytes;
/// malformed datagrams get the same error class in C as in Rust.
#[test]
fn c_decodes_rust_frames_and_malformed_input_alike() -> TestResult {
    let Some(stub) = build_stub("decode")? else {
        return Ok(());
    };
    let mut frames = golden_frames();
    let mut g = SplitMix64::new(0x5EED);
    frames.extend((0..300).map(|i| random_frame(&mut g, i)));
    let bad = malformed();
    let mut input = Vec::new();
    let datagrams: Vec<Vec<u8>> = frames
        .iter()
        .map(encode)
        .chain(bad.iter().cloned())
        .collect();
    for d in &datagrams {
        input.extend_from_slice(&(d.len() as u32).to_le_bytes());
        input.extend_from_slice(d);
    }
    let mut child = Command::new(&stub.exe)
        .arg("--decode")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()?;
    let mut stdin = child.stdin.take().ok_or("no stdin")?;
    let writer = std::thread::spawn(move || stdin.write_all(&input));
    let mut text = String::new();
    child
        .stdout
        .take()
        .ok_or("no stdout")?
        .read_to_string(&mut text)?;
    writer.join().map_err(|_| "writer panicked")??;
    assert!(child.wait()?.success());
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), datagrams.len());
    let mut classes = Vec::new();
    for (d, line) in datagrams.iter().zip(&lines) {
        match decode(d) {
            Ok(frame) => {
                let expected = format!("OK {}{}", hex(d), dump(&frame));
                assert_eq!(*line, expected);
            }
            Err(err) => {
                assert_eq!(*line, format!("ERR {}", c_code(&err)), "{err:?}");
                classes.push(c_code(&err));
            }
        }
    }
    classes.sort_unstable();
    classes.dedup();
    assert_eq!(
        classes,
        (-9..=-1).collect::<Vec<i32>>(),
        "every error class"
    );
    Ok(())
}

/// The stub's load model, computed in Rust with the same operations in the same order.
struct RlModel {
    i: [f64; 3],
    dt_over_l: f64,
}

impl RlModel {
    fn apply(&mut self, d: [f64; 3]) {
        let mean = (d[0] + d[1] + d[2]) / 3.0;
        for (i, dx) in self.i.iter_mut().zip(d) {
            let u = (dx - mean) * 48.0;
            *i += self.dt_over_l * (u - 0.5 * *i);
        }
    }
}

/// The running stub; killed if the test fails before it exits (so no stub outlives it).
struct Running(Option<std::process::Child>);

impl Running {
    fn wait_with_output(mut self) -> std::io::Result<std::process::Output> {
        match self.0.take() {
            Some(child) => child.wait_with_output(),
            None => Err(std::io::Error::other("stub already reaped")),
        }
    }
}

impl Drop for Running {
    fn drop(&mut self) {
        if let Some(child) = &mut self.0 {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

fn spawn_stub(stub: &Path, periods: u64) -> Result<(Running, u16), Box<dyn std::error::Error>> {
    let mut child = Command::new(stub)
        .args(["0", &periods.to_string()])
        .stdout(Stdio::piped())
        .spawn()?;
    let mut first = String::new();
    let stdout = child.stdout.take().ok_or("no stdout")?;
    let mut reader = BufReader::new(stdout);
    reader.read_line(&mut first)?;
    let port: u16 = first
        .strip_prefix("LISTENING ")
        .ok_or_else(|| format!("unexpected first line {first:?}"))?
        .trim()
        .parse()?;
    child.stdout = Some(reader.into_inner());
    Ok((Running(Some(child)), port))
}

fn recv(sock: &UdpSocket, buf: &mut [u8]) -> Result<usize, Box<dyn std::error::Error>> {
    Ok(sock.recv(buf)?)
}

fn now_ns(start: std::time::Instant) -> u64 {
    start.elapsed().as_nanos() as u64
}

/// HELLO, 300 lockstep periods of MEAS/ACT and BYE between the C board and a Rust host on
/// 127.0.0.1: zero bad frames either side, every MEAS in order, the board's currents equal
/// to the model's bits, balanced (sum zero) and below U_dc / R.
#[test]
fn udp_session_with_the_c_board() -> TestResult {
    const PERIODS: u64 = 300;
    let Some(stub) = build_stub("udp")? else {
        return Ok(());
    };
    let (child, port) = spawn_stub(&stub.exe, PERIODS)?;
    let sock = UdpSocket::bind("127.0.0.1:0")?;
    sock.connect(("127.0.0.1", port))?;
    sock.set_read_timeout(Some(Duration::from_secs(3)))?;
    let start = std::time::Instant::now();
    let mut tx = [0_u8; MAX_FRAME_LEN];
    let mut rx = [0_u8; MAX_FRAME_LEN + 1];

    let nonce = 0x1234_5678_u64;
    let hello = Hello {
        period_ns: 100_000,
        max_consecutive_misses: 3,
        watchdog_periods: 40,
        miss_policy: MissPolicy::Hold,
        options: hello_options::WANT_TRUTH,
    };
    let mut hello_buf = [0_u8; rsm_wire::HELLO_FRAME_LEN];
    hello.encode(
        &Header {
            session_id: nonce,
            period: 0,
            send_ns: now_ns(start),
        },
        &mut hello_buf,
    );
    sock.send(&hello_buf)?;
    let n = recv(&sock, &mut rx)?;
    let ack_frame = decode(&rx[..n])?;
    let Payload::HelloAck(ack) = ack_frame.payload else {
        return Err(format!("expected HELLO_ACK, got {ack_frame:?}").into());
    };
    assert_eq!(ack.host_nonce, nonce);
    assert_eq!(ack.name(), Some("c-board-stub"));
    assert_eq!(ack.period_ns, 100_000);
    assert_eq!(ack.options, hello_options::WANT_TRUTH);
    let session = ack_frame.header.session_id;
    assert_ne!(session, 0);

    let mut tracker = RxTracker::host(session, 0);
    let dt = ack.period_ns as f64 * 1e-9;
    let mut model = RlModel {
        i: [0.0; 3],
        dt_over_l: dt / 2e-3,
    };
    let mut previous: Option<(u64, u64, u64)> = None; // (t1, t2, t3) of the last ACT
    let mut round_trips = Vec::new();
    let mut bye = None;
    let mut k = 0_u64;
    while bye.is_none() {
        let n = recv(&sock, &mut rx)?;
        let t2 = now_ns(start);
        match tracker.receive(&rx[..n]) {
            Received::Fresh {
                frame,
                rx: Rx::InOrder,
            } => {
                let Payload::Meas(m) = frame.payload else {
                    unreachable!("the host tracker's periodic kind is MEAS")
                };
                assert_eq!(frame.header.period, k);
                assert_eq!(
                    m.i_abc_a.map(f64::to_bits),
                    model.i.map(f64::to_bits),
                    "k={k}"
                );
                let sum: f64 = m.i_abc_a.iter().sum();
                assert!(sum.abs() < 1e-9, "k={k}: {sum}");
                assert!(m.i_abc_a.iter().all(|i| i.abs() < 48.0 / 0.5));
                assert_eq!((m.board_status, m.frames_bad, m.acts_missing), (0, 0, 0));
                let truth = m.truth.ok_or("truth was granted")?;
                assert_eq!(truth.t_s.to_bits(), (k as f64 * dt).to_bits());
                if k > 0 {
                    assert_eq!((m.last_act_period, m.applied_period), (k - 1, k - 1));
                    let (t1, t2p, t3) = previous.ok_or("previous period")?;
                    let ts = Timestamps {
                        board_meas_tx_ns: t1,
                        host_meas_rx_ns: t2p,
                        host_act_tx_ns: t3,
                        board_act_rx_ns: m.last_act_rx_ns,
                    };
                    let rtt = ts.round_trip_ns().ok_or("negative round trip")?;
                    assert!(rtt < 1_000_000_000);
                    round_trips.push(rtt);
                } else {
                    assert_eq!(m.last_act_period, rsm_wire::NO_PERIOD);
                }
                let d = [
                    0.5 + 0.01 * (k % 37) as f64,
                    0.5 - 0.005 * (k % 23) as f64,
                    0.5,
                ];
                let act = Act {
                    duty_abc: d,
                    u_alpha_beta_v: [0.0, 0.0],
                    speed_ref_rad_s: 0.0,
                    torque_ref_nm: 0.0,
                    controller_status: 0,
                    meas_send_ns: frame.header.send_ns,
                    host_rx_ns: t2,
                };
                let t3 = now_ns(start);
                let header = Header {
                    session_id: session,
                    period: k,
                    send_ns: t3,
                };
                let frame = Frame {
                    header,
                    payload: Payload::Act(act),
                };
                let len = frame.encode(&mut tx)?;
                sock.send(&tx[..len])?;
                previous = Some((act.meas_send_ns, t2, t3));
                model.apply(d);
                k += 1;
            }
            Received::Control(Frame {
                payload: Payload::Bye(b),
                ..
            }) => bye = Some(b),
            other => return Err(format!("period {k}: unexpected {other:?}").into()),
        }
    }
    let out = child.wait_with_output()?;
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}");
    assert_eq!(
        text.trim(),
        format!("DONE periods={PERIODS} misses=0 bad_frames=0")
    );
    assert_eq!(bye.map(|b| b.reason), Some(bye_reason::END_OF_RUN));
    assert_eq!(k, PERIODS);
    let c = tracker.counters();
    assert_eq!(
        (c.accepted, c.in_order, c.dropped(), c.lost()),
        (PERIODS, PERIODS, 0, 0)
    );
    assert_eq!(round_trips.len() as u64, PERIODS - 1);
    round_trips.sort_unstable();
    println!(
        "C board round trip on loopback: median {} ns, max {} ns",
        round_trips[round_trips.len() / 2],
        round_trips[round_trips.len() - 1]
    );
    Ok(())
}

/// A HELLO of another version gets a BYE VERSION_UNSUPPORTED naming the board's version
/// (a v1 frame, so this side can read it); a v1 HELLO then opens the session.
#[test]
fn c_board_refuses_another_version() -> TestResult {
    let Some(stub) = build_stub("version")? else {
        return Ok(());
    };
    let (child, port) = spawn_stub(&stub.exe, 0)?;
    let sock = UdpSocket::bind("127.0.0.1:0")?;
    sock.connect(("127.0.0.1", port))?;
    sock.set_read_timeout(Some(Duration::from_secs(3)))?;
    let mut hello = [0_u8; rsm_wire::HELLO_FRAME_LEN];
    Hello::default().encode(&Header::default(), &mut hello);
    let mut v2 = hello.to_vec();
    v2[4] = 2;
    reseal(&mut v2);
    assert_eq!(
        decode(&v2),
        Err(WireError::Version {
            got: 2,
            supported: 1
        })
    );
    sock.send(&v2)?;
    let mut rx = [0_u8; MAX_FRAME_LEN + 1];
    let n = recv(&sock, &mut rx)?;
    let Payload::Bye(b) = decode(&rx[..n])?.payload else {
        return Err("expected BYE".into());
    };
    assert_eq!((b.reason, b.detail), (bye_reason::VERSION_UNSUPPORTED, 1));
    sock.send(&hello)?;
    let n = recv(&sock, &mut rx)?;
    assert_eq!(decode(&rx[..n])?.kind(), Kind::HelloAck);
    let n = recv(&sock, &mut rx)?;
    assert_eq!(decode(&rx[..n])?.kind(), Kind::Bye);
    let out = child.wait_with_output()?;
    assert!(out.status.success());
    assert_eq!(
        String::from_utf8_lossy(&out.stdout).trim(),
        "DONE periods=0 misses=0 bad_frames=1"
    );
    Ok(())
}

/// The C board drops a corrupted ACT, an ACT of another session and a stale ACT (counting
/// each in `frames_bad`) and applies the right one: 5 periods, the bad ones at period 2.
#[test]
fn c_board_drops_bad_actuations() -> TestResult {
    const PERIODS: u64 = 5;
    let Some(stub) = build_stub("bad")? else {
        return Ok(());
    };
    let (child, port) = spawn_stub(&stub.exe, PERIODS)?;
    let sock = UdpSocket::bind("127.0.0.1:0")?;
    sock.connect(("127.0.0.1", port))?;
    sock.set_read_timeout(Some(Duration::from_secs(3)))?;
    let mut hello = [0_u8; rsm_wire::HELLO_FRAME_LEN];
    Hello {
        period_ns: 100_000,
        max_consecutive_misses: 3,
        watchdog_periods: 40,
        ..Hello::default()
    }
    .encode(&Header::default(), &mut hello);
    sock.send(&hello)?;
    let mut rx = [0_u8; MAX_FRAME_LEN + 1];
    let n = recv(&sock, &mut rx)?;
    let session = decode(&rx[..n])?.header.session_id;
    let mut tracker = RxTracker::host(session, 0);
    let mut bad_seen = Vec::new();
    let mut k = 0;
    loop {
        let n = recv(&sock, &mut rx)?;
        match tracker.receive(&rx[..n]) {
            Received::Fresh { frame, .. } => {
                let Payload::Meas(m) = frame.payload else {
                    unreachable!("the host tracker's periodic kind is MEAS")
                };
                bad_seen.push(m.frames_bad);
                assert_eq!(m.acts_missing, 0);
                let act = |session_id: u64, period: u64| {
                    let mut b = [0_u8; rsm_wire::ACT_FRAME_LEN];
                    Act {
                        duty_abc: [0.6, 0.4, 0.5],
                        ..Act::default()
                    }
                    .encode(
                        &Header {
                            session_id,
                            period,
                            send_ns: 0,
                        },
                        &mut b,
                    );
                    b
                };
                if k == 2 {
                    let mut corrupt = act(session, k);
                    corrupt[50] ^= 0x10;
                    sock.send(&corrupt)?;
                    sock.send(&act(session ^ 1, k))?;
                    sock.send(&act(session, k - 1))?;
                }
                sock.send(&act(session, k))?;
                k += 1;
            }
            Received::Control(Frame {
                payload: Payload::Bye(_),
                ..
            }) => break,
            other => return Err(format!("unexpected {other:?}").into()),
        }
    }
    assert_eq!(k, PERIODS);
    assert_eq!(bad_seen, vec![0, 0, 0, 3, 3]);
    let out = child.wait_with_output()?;
    assert!(out.status.success());
    assert_eq!(
        String::from_utf8_lossy(&out.stdout).trim(),
        format!("DONE periods={PERIODS} misses=0 bad_frames=3")
    );
    Ok(())
}
