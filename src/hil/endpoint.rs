//! `rsm-hil io-endpoint`: the plant emulator behind the wire, standing in for an I/O board
//! (wire protocol v1, `docs/wire-protocol.md`).
//!
//! The endpoint runs the plant side's one cycle ([`run_plant_loop`]) over a [`UdpLink`]
//! instead of iceoryx2, so a lockstep run through a `bridge` is bit-identical to the
//! emulator run and to `simulate`. Like a board it owns the safe state:
//!
//! - **handshake**: it waits for a HELLO, refuses another protocol version (BYE
//!   `VERSION_UNSUPPORTED`, detail = the version it speaks) or another period (BYE
//!   `HELLO_REJECTED`), and answers HELLO_ACK with a fresh session id. The HELLO decides
//!   lockstep or realtime, the miss policy, `max_consecutive_misses` and the watchdog; the
//!   plant's model comes from the endpoint's own configuration.
//! - **realtime**: it owns the period clock ([`PeriodicClock`](rsm_ipc::PeriodicClock)); ACT
//!   k is applied over period k+1 when it arrived before the update instant (the start of
//!   period k+1), otherwise the miss policy holds or zeroes; **lockstep**: it waits for each
//!   ACT.
//! - **safe state** (zero vector, load-machine torque off; reported by STATUS and the
//!   `WATCHDOG_SAFE_STATE` bit) after `max_consecutive_misses` consecutive periods without
//!   their ACT, or at the first miss once the host is gone: a BYE other than `END_OF_RUN`,
//!   or no valid frame for `watchdog_periods` periods.
//! - A BYE `END_OF_RUN` ends the session cleanly.
//!
//! The real-time path (encode, send, receive, decode) allocates nothing: one preallocated
//! buffer per direction.

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use rsm_config::{MissPolicy, RunMode};
use rsm_ipc::{CycleTiming, Measurement, PlantTruth, Setpoint, cycle_flags, monotonic_now_ns};
use rsm_plant::Plant;
use rsm_wire::{
    Act, Bye, Frame, Header, HelloAck, Meas, NO_PERIOD, Payload, Received as WireReceived,
    RxTracker, Status, Truth, board_status, bye_reason, capabilities, hello_options, status_reason,
};
use serde::{Deserialize, Serialize};

use crate::hil::monitor::{Received, SafeStateCause};
use crate::hil::plant::{PlantLink, PlantProcessError, PlantReport, run_plant_loop};
use crate::hil::setup::{ProcessSetup, Role};
use crate::simulation::zero_actuation;

/// How long the endpoint waits for a HELLO before it gives up (a board would wait forever;
/// the endpoint under the launcher must not outlive a failed start).
pub const HELLO_TIMEOUT: Duration = Duration::from_secs(60);
/// The board name the endpoint announces in HELLO_ACK.
pub const BOARD_NAME: &str = "rsm-hil io-endpoint";

/// Failure of the endpoint process.
#[derive(Debug, thiserror::Error)]
pub enum EndpointError {
    /// The listen address cannot be bound.
    #[error("--listen {address}: cannot bind the UDP socket: {source}")]
    Bind {
        /// The address.
        address: SocketAddr,
        /// The reason.
        #[source]
        source: std::io::Error,
    },
    /// The socket failed.
    #[error("UDP socket {address}: {source}")]
    Socket {
        /// The local address.
        address: SocketAddr,
        /// The reason.
        #[source]
        source: std::io::Error,
    },
    /// No host said HELLO in time.
    #[error("no HELLO from a host on {address} within {timeout_s} s")]
    NoHello {
        /// The listen address.
        address: SocketAddr,
        /// The timeout in s.
        timeout_s: u64,
    },
    /// The plant side failed (or stopped in the safe state).
    #[error(transparent)]
    Plant(#[from] PlantProcessError),
}

/// What the endpoint reports at the end (one JSON line on stdout).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct EndpointReport {
    /// The plant side's report.
    pub plant: PlantReport,
    /// The session id it chose.
    pub session_id: u64,
    /// ACTs that arrived after their update instant.
    pub acts_late: u64,
    /// Periods applied without their ACT (held or zeroed).
    pub acts_missing: u64,
    /// Datagrams dropped: malformed, bad CRC, wrong session, duplicate, reordered or stale.
    pub frames_bad: u64,
    /// Whether the host ended the session with BYE `END_OF_RUN`.
    pub host_said_bye: bool,
}

static STOP_REQUESTED: AtomicBool = AtomicBool::new(false);

extern "C" fn on_stop_signal(_: libc::c_int) {
    STOP_REQUESTED.store(true, Ordering::SeqCst);
}

/// Catches SIGINT and SIGTERM (a flag the loop reads).
fn catch_stop_signals() {
    let handler: extern "C" fn(libc::c_int) = on_stop_signal;
    for signal in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
        unsafe { libc::signal(signal, handler as libc::sighandler_t) };
    }
}

/// What a host's BYE says (the details are those of the rsm-hil host,
/// `docs/wire-protocol.md` section 2.7).
fn host_bye_text(bye: &Bye) -> String {
    let reason = match bye.reason {
        bye_reason::SHUTDOWN => "SHUTDOWN",
        bye_reason::PEER_SILENT => "PEER_SILENT",
        bye_reason::ERROR => "ERROR",
        bye_reason::VERSION_UNSUPPORTED => "VERSION_UNSUPPORTED",
        bye_reason::HELLO_REJECTED => "HELLO_REJECTED",
        _ => "an unknown reason",
    };
    let detail = match (bye.reason, bye.detail) {
        (bye_reason::ERROR, crate::hil::bridge::BYE_DETAIL_CONTROLLER_GONE) => {
            " (the host's controller is gone)"
        }
        (bye_reason::ERROR, crate::hil::bridge::BYE_DETAIL_FOREIGN_PUBLISHER) => {
            " (a second Actuation publisher appeared on the host's run: exactly one \
             controller may drive the machine)"
        }
        _ => "",
    };
    format!("BYE {reason} {}, detail {}{detail}", bye.reason, bye.detail)
}

/// A session id: never 0, different for every start (the clock and the pid).
fn new_session_id() -> u64 {
    let mut x = monotonic_now_ns() ^ (u64::from(std::process::id()) << 32);
    // SplitMix64 finaliser: spreads the bits.
    x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    (x ^ (x >> 31)).max(1)
}

/// Runs the endpoint: binds `listen`, calls `on_ready`, waits for a host's HELLO, then runs
/// the plant side until the host says BYE, the safe state or a stop signal.
pub fn run_endpoint(
    setup: &ProcessSetup,
    listen: SocketAddr,
    on_ready: impl FnOnce(),
) -> Result<EndpointReport, EndpointError> {
    catch_stop_signals();
    let socket = UdpSocket::bind(listen).map_err(|source| EndpointError::Bind {
        address: listen,
        source,
    })?;
    let local = socket.local_addr().unwrap_or(listen);
    let socket_error = |source| EndpointError::Socket {
        address: local,
        source,
    };
    on_ready();
    let session_id = new_session_id();
    let mut setup = setup.clone();
    let (peer, hello) = loop {
        let (peer, hello) = wait_hello(&socket, local)?;
        match accept_hello(&setup, &hello) {
            Ok(()) => break (peer, hello),
            Err((reason, detail)) => {
                eprintln!(
                    "io-endpoint: refused the HELLO of {peer}: {}",
                    refusal_text(reason, detail, &setup)
                );
                send_bye(&socket, peer, session_id, reason, detail).map_err(socket_error)?;
            }
        }
    };
    let (wire_hello, host_nonce) = hello;
    let run = &mut setup.config.run;
    run.mode = if wire_hello.options & hello_options::LOCKSTEP != 0 {
        RunMode::Lockstep
    } else {
        RunMode::Realtime
    };
    run.max_consecutive_misses = u64::from(wire_hello.max_consecutive_misses.max(1));
    run.miss_policy = match wire_hello.miss_policy {
        rsm_wire::MissPolicy::Hold => MissPolicy::Hold,
        rsm_wire::MissPolicy::Zero => MissPolicy::Zero,
    };
    let ack = Frame {
        header: Header {
            session_id,
            period: NO_PERIOD,
            send_ns: monotonic_now_ns(),
        },
        payload: Payload::HelloAck(HelloAck {
            period_ns: wire_hello.period_ns,
            capabilities: capabilities::HAS_TRUTH | capabilities::LOCKSTEP,
            host_nonce,
            max_consecutive_misses: wire_hello.max_consecutive_misses.max(1),
            watchdog_periods: wire_hello.watchdog_periods.max(1),
            miss_policy: wire_hello.miss_policy,
            options: wire_hello.options & (hello_options::LOCKSTEP | hello_options::WANT_TRUTH),
            board_name: HelloAck::name_field(BOARD_NAME),
        }),
    };
    let mut out = [0_u8; rsm_wire::MAX_DATAGRAM_LEN];
    let n = ack.encode(&mut out).unwrap_or(0);
    socket.send_to(&out[..n], peer).map_err(socket_error)?;
    eprintln!(
        "io-endpoint: session {session_id:#018x} with {peer} ({}, {} ns)",
        match setup.config.run.mode {
            RunMode::Lockstep => "lockstep",
            RunMode::Realtime => "realtime",
        },
        wire_hello.period_ns
    );
    let plant = Plant::new(
        &setup.config,
        &setup.machine,
        setup.scenario.speed_ref_rad_s,
    )
    .map_err(PlantProcessError::from)?;
    let mut link = UdpLink::new(
        socket,
        local,
        peer,
        session_id,
        &setup,
        wire_hello.watchdog_periods.max(1),
        wire_hello.options & hello_options::WANT_TRUTH != 0,
    );
    link.hello_ack = Some((ack, host_nonce));
    // The board's stand-in takes the plant's place: with the shared-CPU placement it runs on
    // the CPU of the bridge and the controller, so each UDP hand-off between it and the
    // bridge is a wake-up on the same CPU, as the plant's is (issue 12); a real board has
    // none of this cost on the host.
    for w in setup
        .apply_realtime(Role::Plant)
        .map_err(PlantProcessError::from)?
    {
        eprintln!("io-endpoint: warning: {w}");
    }
    // The host decides the length of the run: it ends with its BYE.
    let result = run_plant_loop(&setup, plant, &mut link, Some(u64::MAX - 1));
    let mut report = EndpointReport {
        session_id,
        acts_late: link.acts_late,
        acts_missing: link.acts_missing,
        frames_bad: link.tracker.counters().dropped() + link.frames_invalid,
        host_said_bye: link.end_of_run,
        ..EndpointReport::default()
    };
    match result {
        Ok(mut plant_report) => {
            // A BYE `END_OF_RUN` stopped the loop, not a signal.
            plant_report.interrupted &= !link.end_of_run;
            // The endpoint closes one cycle more than the host ran (the one the BYE ended).
            report.plant = plant_report;
            Ok(report)
        }
        Err(e) => {
            if let PlantProcessError::SafeState { seq, .. } = &e {
                let last = link.last_act_period;
                eprintln!(
                    "io-endpoint: safe state from period {}: {} periods after the last ACT \
                     (period {}), {:.2} ms after the host's last valid frame",
                    seq + 1,
                    if last == NO_PERIOD {
                        seq + 1
                    } else {
                        seq.saturating_sub(last)
                    },
                    if last == NO_PERIOD {
                        "none".to_owned()
                    } else {
                        last.to_string()
                    },
                    link.safe_state_ns.saturating_sub(link.last_host_rx_ns) as f64 / 1e6
                );
                if let Some(bye) = link.host_bye {
                    eprintln!(
                        "io-endpoint: the host ended the session: {}",
                        host_bye_text(&bye)
                    );
                }
            }
            Err(e.into())
        }
    }
}

/// Why a HELLO was refused, in words.
fn refusal_text(reason: u32, detail: u32, setup: &ProcessSetup) -> String {
    match reason {
        bye_reason::VERSION_UNSUPPORTED => {
            format!("protocol version not supported (this endpoint speaks version {detail})")
        }
        _ => format!(
            "period {detail} ns requested, the configuration {} runs {} ns",
            setup.config.file().display(),
            setup.period_ns()
        ),
    }
}

/// Whether `hello` can be served: `Err((bye reason, detail))` if not.
fn accept_hello(setup: &ProcessSetup, hello: &(rsm_wire::Hello, u64)) -> Result<(), (u32, u32)> {
    let (hello, _) = hello;
    if hello.period_ns != setup.period_ns() {
        return Err((
            bye_reason::HELLO_REJECTED,
            u32::try_from(hello.period_ns).unwrap_or(u32::MAX),
        ));
    }
    Ok(())
}

/// Waits for a HELLO; a HELLO of another protocol version is answered with BYE
/// `VERSION_UNSUPPORTED` at once. Returns the host's address, the HELLO and its nonce.
#[allow(clippy::type_complexity)]
fn wait_hello(
    socket: &UdpSocket,
    local: SocketAddr,
) -> Result<(SocketAddr, (rsm_wire::Hello, u64)), EndpointError> {
    let socket_error = |source| EndpointError::Socket {
        address: local,
        source,
    };
    socket
        .set_read_timeout(Some(Duration::from_millis(20)))
        .map_err(socket_error)?;
    let start = std::time::Instant::now();
    let mut buf = [0_u8; rsm_wire::MAX_DATAGRAM_LEN];
    loop {
        if STOP_REQUESTED.load(Ordering::SeqCst) || start.elapsed() > HELLO_TIMEOUT {
            return Err(EndpointError::NoHello {
                address: local,
                timeout_s: HELLO_TIMEOUT.as_secs(),
            });
        }
        let (n, peer) = match socket.recv_from(&mut buf) {
            Ok(r) => r,
            Err(e) if is_timeout(&e) => continue,
            Err(e) => return Err(socket_error(e)),
        };
        match rsm_wire::decode(&buf[..n]) {
            Ok(Frame {
                header,
                payload: Payload::Hello(hello),
            }) => return Ok((peer, (hello, header.session_id))),
            Ok(_) => {}
            Err(rsm_wire::WireError::Version { got, supported }) => {
                eprintln!(
                    "io-endpoint: {peer} speaks protocol version {got}, this endpoint {supported}"
                );
                send_bye(
                    socket,
                    peer,
                    0,
                    bye_reason::VERSION_UNSUPPORTED,
                    u32::from(supported),
                )
                .map_err(socket_error)?;
            }
            Err(_) => {}
        }
    }
}

fn send_bye(
    socket: &UdpSocket,
    peer: SocketAddr,
    session_id: u64,
    reason: u32,
    detail: u32,
) -> std::io::Result<()> {
    let bye = Frame {
        header: Header {
            session_id,
            period: NO_PERIOD,
            send_ns: monotonic_now_ns(),
        },
        payload: Payload::Bye(Bye { reason, detail }),
    };
    let mut out = [0_u8; rsm_wire::MAX_DATAGRAM_LEN];
    let n = bye.encode(&mut out).unwrap_or(0);
    socket.send_to(&out[..n], peer).map(|_| ())
}

/// Whether a socket error is a receive timeout.
pub fn is_timeout(e: &std::io::Error) -> bool {
    matches!(
        e.kind(),
        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
    )
}

/// The endpoint's side of the wire: the plant side's samples go out as MEAS, actuations
/// come in as ACT; what the board reports about each period rides in the next MEAS.
pub struct UdpLink {
    socket: UdpSocket,
    local: SocketAddr,
    peer: SocketAddr,
    session_id: u64,
    tracker: RxTracker,
    with_truth: bool,
    policy: MissPolicy,
    watchdog_ns: u64,
    /// Last instant a valid frame of the session came from the host.
    last_host_rx_ns: u64,
    /// What the next MEAS reports.
    board_status: u64,
    applied_period: u64,
    update_ns: u64,
    last_act_period: u64,
    last_act_rx_ns: u64,
    acts_late: u64,
    acts_missing: u64,
    consecutive_misses: u64,
    frames_invalid: u64,
    /// A late ACT arrived since the last MEAS.
    late_since_meas: bool,
    end_of_run: bool,
    host_gone: bool,
    /// The host's BYE other than `END_OF_RUN`, if one came.
    host_bye: Option<Bye>,
    safe_state_sent: bool,
    /// When the safe state was entered.
    safe_state_ns: u64,
    /// The HELLO_ACK of the session and the host's nonce: a repeated HELLO of the same host
    /// (its first HELLO_ACK was lost) is answered again.
    hello_ack: Option<(Frame, u64)>,
    rx: [u8; rsm_wire::MAX_DATAGRAM_LEN],
    tx: [u8; rsm_wire::MAX_DATAGRAM_LEN],
}

impl UdpLink {
    fn new(
        socket: UdpSocket,
        local: SocketAddr,
        peer: SocketAddr,
        session_id: u64,
        setup: &ProcessSetup,
        watchdog_periods: u32,
        with_truth: bool,
    ) -> Self {
        Self {
            socket,
            local,
            peer,
            session_id,
            tracker: RxTracker::board(session_id, 0),
            with_truth,
            policy: setup.config.run.miss_policy,
            // Lockstep has no wall-clock deadlines: the host is gone when it says so (or
            // after the lockstep answer timeout of the plant loop).
            watchdog_ns: match setup.config.run.mode {
                RunMode::Lockstep => u64::MAX,
                RunMode::Realtime => setup
                    .period_ns()
                    .saturating_mul(u64::from(watchdog_periods)),
            },
            last_host_rx_ns: monotonic_now_ns(),
            board_status: 0,
            applied_period: NO_PERIOD,
            update_ns: 0,
            last_act_period: NO_PERIOD,
            last_act_rx_ns: 0,
            acts_late: 0,
            acts_missing: 0,
            consecutive_misses: 0,
            frames_invalid: 0,
            late_since_meas: false,
            end_of_run: false,
            host_gone: false,
            host_bye: None,
            safe_state_sent: false,
            safe_state_ns: 0,
            hello_ack: None,
            rx: [0; rsm_wire::MAX_DATAGRAM_LEN],
            tx: [0; rsm_wire::MAX_DATAGRAM_LEN],
        }
    }

    fn socket_error(&self, source: std::io::Error) -> PlantProcessError {
        PlantProcessError::Link(format!(
            "UDP socket {} to {}: {source}",
            self.local, self.peer
        ))
    }

    fn send(&mut self, frame: &Frame) -> Result<(), PlantProcessError> {
        let n = frame
            .encode(&mut self.tx)
            .map_err(|e| PlantProcessError::Link(format!("cannot encode a frame: {e}")))?;
        match self.socket.send_to(&self.tx[..n], self.peer) {
            Ok(_) => Ok(()),
            // The host's socket is gone (ICMP port unreachable on loopback): the watchdog
            // decides, not the send.
            Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => Ok(()),
            Err(e) => Err(self.socket_error(e)),
        }
    }

    fn header(&self, period: u64) -> Header {
        Header {
            session_id: self.session_id,
            period,
            send_ns: monotonic_now_ns(),
        }
    }
}

impl PlantLink for UdpLink {
    fn connect(&mut self) -> Result<(), PlantProcessError> {
        Ok(())
    }

    fn publish_sample(
        &mut self,
        _setpoint: Option<&Setpoint>,
        truth: Option<&PlantTruth>,
        measurement: &Measurement,
    ) -> Result<(), PlantProcessError> {
        let mut status = self.board_status;
        if self.late_since_meas {
            status |= board_status::ACTUATION_LATE;
        }
        self.late_since_meas = false;
        let meas = Meas {
            t_sample_ns: measurement.t_sample_ns,
            i_abc_a: measurement.i_abc_a,
            theta_m_rad: measurement.theta_m_rad,
            omega_m_rad_s: measurement.omega_m_rad_s,
            u_dc_v: measurement.u_dc_v,
            board_status: status,
            applied_period: self.applied_period,
            update_ns: self.update_ns,
            last_act_period: self.last_act_period,
            last_act_rx_ns: self.last_act_rx_ns,
            acts_late: u32::try_from(self.acts_late).unwrap_or(u32::MAX),
            acts_missing: u32::try_from(self.acts_missing).unwrap_or(u32::MAX),
            consecutive_misses: u32::try_from(self.consecutive_misses).unwrap_or(u32::MAX),
            frames_bad: u32::try_from(self.tracker.counters().dropped() + self.frames_invalid)
                .unwrap_or(u32::MAX),
            truth: truth.filter(|_| self.with_truth).map(truth_on_wire),
        };
        let frame = Frame {
            header: self.header(measurement.seq),
            payload: Payload::Meas(meas),
        };
        self.send(&frame)
    }

    fn publish_timing(&mut self, timing: &CycleTiming) -> Result<(), PlantProcessError> {
        self.update_ns = monotonic_now_ns();
        self.board_status = 0;
        if timing.flags & cycle_flags::HELD != 0 {
            self.acts_missing += 1;
            self.consecutive_misses += 1;
            match self.policy {
                MissPolicy::Hold => self.board_status |= board_status::ACTUATION_HELD,
                MissPolicy::Zero => {
                    self.board_status |= board_status::ACTUATION_ZEROED;
                    self.applied_period = NO_PERIOD;
                }
            }
        } else {
            self.consecutive_misses = 0;
            self.applied_period = timing.seq;
        }
        if timing.flags & cycle_flags::SAFE_STATE != 0 {
            self.board_status |= board_status::WATCHDOG_SAFE_STATE;
            self.applied_period = NO_PERIOD;
        }
        Ok(())
    }

    fn publish_truth(&mut self, _truth: &PlantTruth) -> Result<(), PlantProcessError> {
        Ok(())
    }

    fn wait_actuation(
        &mut self,
        seq: u64,
        deadline_ns: u64,
    ) -> Result<Option<Received>, PlantProcessError> {
        loop {
            if self.end_of_run || STOP_REQUESTED.load(Ordering::Relaxed) {
                return Ok(None);
            }
            let now = monotonic_now_ns();
            if now >= deadline_ns {
                return Ok(None);
            }
            // A zero timeout means "block forever" to the socket: at least 1 us.
            let wait = Duration::from_nanos((deadline_ns - now).max(1_000));
            if let Err(e) = self.socket.set_read_timeout(Some(wait)) {
                return Err(self.socket_error(e));
            }
            let n = match self.socket.recv_from(&mut self.rx) {
                Ok((n, from)) if from == self.peer => n,
                // Datagrams from anyone but the session's host are not frames of it.
                Ok(_) => {
                    self.frames_invalid += 1;
                    continue;
                }
                Err(e) if is_timeout(&e) => continue,
                Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => continue,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(self.socket_error(e)),
            };
            let t_rx_ns = monotonic_now_ns();
            match self.tracker.receive(&self.rx[..n]) {
                WireReceived::Fresh {
                    frame:
                        Frame {
                            header,
                            payload: Payload::Act(act),
                        },
                    ..
                } => {
                    self.last_host_rx_ns = t_rx_ns;
                    self.last_act_period = header.period;
                    self.last_act_rx_ns = t_rx_ns;
                    if header.period == seq {
                        return Ok(Some(Received {
                            actuation: actuation_from_wire(header.period, &act),
                            t_act_rx_ns: t_rx_ns,
                        }));
                    }
                    // Fresh but for an earlier period: it came after its update instant.
                    self.acts_late += 1;
                    self.late_since_meas = true;
                }
                WireReceived::Dropped { rx, .. } => {
                    if rx == rsm_wire::Rx::Late {
                        self.acts_late += 1;
                        self.late_since_meas = true;
                    }
                }
                WireReceived::Control(Frame {
                    payload: Payload::Bye(bye),
                    ..
                }) => {
                    self.last_host_rx_ns = t_rx_ns;
                    if bye.reason == bye_reason::END_OF_RUN {
                        self.end_of_run = true;
                    } else {
                        self.host_gone = true;
                        self.host_bye = Some(bye);
                        return Ok(None);
                    }
                }
                WireReceived::Control(Frame {
                    header,
                    payload: Payload::Hello(_),
                }) => {
                    if let Some((mut ack, nonce)) = self.hello_ack
                        && header.session_id == nonce
                    {
                        ack.header.send_ns = monotonic_now_ns();
                        self.send(&ack)?;
                    }
                }
                WireReceived::Control(_) | WireReceived::Fresh { .. } => {}
                WireReceived::Invalid(_) => {}
            }
        }
    }

    fn termination_requested(&self) -> bool {
        self.end_of_run || STOP_REQUESTED.load(Ordering::Relaxed)
    }

    fn peer_gone(&self) -> bool {
        self.host_gone || monotonic_now_ns().saturating_sub(self.last_host_rx_ns) > self.watchdog_ns
    }

    fn on_safe_state(&mut self, cause: SafeStateCause) {
        if self.safe_state_sent {
            return;
        }
        self.safe_state_sent = true;
        self.safe_state_ns = monotonic_now_ns();
        let (reason, detail) = match cause {
            SafeStateCause::ConsecutiveMisses(n) => (
                status_reason::MISS_LIMIT,
                u32::try_from(n).unwrap_or(u32::MAX),
            ),
            SafeStateCause::ControllerGone => (status_reason::HOST_SILENT, 0),
        };
        let frame = Frame {
            header: self.header(NO_PERIOD),
            payload: Payload::Status(Status {
                reason,
                detail,
                board_status: board_status::WATCHDOG_SAFE_STATE,
                last_act_period: self.last_act_period,
                last_act_rx_ns: self.last_act_rx_ns,
            }),
        };
        // Best effort: the host may be gone.
        let _ = self.send(&frame);
    }
}

/// The emulator's truth as a MEAS carries it (its sequence number is the period index).
pub fn truth_on_wire(t: &PlantTruth) -> Truth {
    Truth {
        t_s: t.t_s,
        i_dq_a: t.i_dq_a,
        psi_dq_wb: t.psi_dq_wb,
        torque_rsm_nm: t.torque_rsm_nm,
        torque_load_nm: t.torque_load_nm,
        omega_m_rad_s: t.omega_m_rad_s,
        theta_m_rad: t.theta_m_rad,
        u_dc_v: t.u_dc_v,
        u_applied_dq_v: t.u_applied_dq_v,
    }
}

/// The truth of period `seq` from a MEAS.
pub fn truth_from_wire(seq: u64, t: &Truth) -> PlantTruth {
    PlantTruth {
        seq,
        t_s: t.t_s,
        i_dq_a: t.i_dq_a,
        psi_dq_wb: t.psi_dq_wb,
        torque_rsm_nm: t.torque_rsm_nm,
        torque_load_nm: t.torque_load_nm,
        omega_m_rad_s: t.omega_m_rad_s,
        theta_m_rad: t.theta_m_rad,
        u_dc_v: t.u_dc_v,
        u_applied_dq_v: t.u_applied_dq_v,
    }
}

/// The actuation of period `seq` an ACT carries: what a board applies (duty cycles, the
/// alpha-beta reference and the controller's status; the controller's instants stay on the
/// host).
pub fn actuation_from_wire(seq: u64, act: &Act) -> rsm_ipc::Actuation {
    rsm_ipc::Actuation {
        seq,
        u_alpha_beta_v: act.u_alpha_beta_v,
        duty_abc: act.duty_abc,
        status: act.controller_status,
        ..zero_actuation()
    }
}

/// The measurement of period `seq` from a MEAS.
pub fn measurement_from_wire(seq: u64, m: &Meas) -> Measurement {
    Measurement {
        seq,
        t_sample_ns: m.t_sample_ns,
        i_abc_a: m.i_abc_a,
        theta_m_rad: m.theta_m_rad,
        omega_m_rad_s: m.omega_m_rad_s,
        u_dc_v: m.u_dc_v,
    }
}

/// Whether the MEAS's header says it carries the emulator's truth.
pub fn has_truth(frame: &Frame) -> bool {
    matches!(&frame.payload, Payload::Meas(m) if m.truth.is_some())
}
